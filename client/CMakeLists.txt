# The client side of the lifting service, for thin devices: gRPC + protobuf
# only (handlift_proto), no Eigen, no core.
#   handlift_client   (handlift::client)   C++ API + C ABI, static, PIC
#   handlift_client_c (handlift::client_c) the C ABI as a shared library that
#                     exports only hl_* (Unity P/Invoke, Android NDK)
#   handlift-client   the streaming tool (docs/client.md)
# Installed with `cmake --install <build> [--component client]`:
# headers, libraries and the CMake package (find_package(handlift)).
handlift_unoptimised_when_sanitized()
find_package(Threads REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
include(GNUInstallDirs)

set(HANDLIFT_CLIENT_SOURCES
  src/backoff.cc
  src/c_api.cc
  src/client.cc
  src/convert.cc
  src/rtt_stats.cc)

add_library(handlift_client STATIC ${HANDLIFT_CLIENT_SOURCES})
add_library(handlift::client ALIAS handlift_client)
set_target_properties(handlift_client PROPERTIES POSITION_INDEPENDENT_CODE ON EXPORT_NAME client)
target_include_directories(handlift_client
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
         $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# BUILD_INTERFACE: the warning flags are ours, not an installed app's.
target_link_libraries(handlift_client
  PUBLIC handlift_proto gRPC::grpc++ protobuf::libprotobuf Threads::Threads
  PRIVATE $<BUILD_INTERFACE:handlift_warnings>)

# The shared C library: the C ABI compiled in, the C++ client taken from the
# static library, every symbol but hl_* hidden.
add_library(handlift_client_c SHARED src/c_api.cc)
add_library(handlift::client_c ALIAS handlift_client_c)
set_target_properties(handlift_client_c PROPERTIES EXPORT_NAME client_c
  VERSION ${PROJECT_VERSION} SOVERSION 1 C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden)
target_include_directories(handlift_client_c PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(handlift_client_c PRIVATE
  $<BUILD_INTERFACE:handlift_client> $<BUILD_INTERFACE:handlift_warnings>)
target_link_options(handlift_client_c PRIVATE
  -Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/src/handlift_client_c.map -Wl,--no-undefined)
set_property(TARGET handlift_client_c APPEND PROPERTY LINK_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/src/handlift_client_c.map)

# The tool: its own small file readers (no handlift_io, which brings core).
add_library(handlift_client_tool_lib STATIC tools/tool_files.cc tools/accuracy.cc)
target_include_directories(handlift_client_tool_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/tools)
target_link_libraries(handlift_client_tool_lib
  PUBLIC handlift_client handlift_proto
  PRIVATE nlohmann_json::nlohmann_json handlift_warnings)
add_executable(handlift-client tools/main.cc)
target_link_libraries(handlift-client PRIVATE handlift_client handlift_client_tool_lib handlift_warnings)

# --- install + CMake package ---------------------------------------------
set_target_properties(handlift_proto PROPERTIES EXPORT_NAME proto)
install(TARGETS handlift_client handlift_client_c handlift_proto EXPORT handliftTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT client
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT client
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT client
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS handlift-client RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT client)
install(DIRECTORY include/handlift DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT client)
# The generated handlift.v1 headers, for apps that want the raw stubs.
install(FILES ${PROJECT_BINARY_DIR}/proto/handlift/v1/handlift.pb.h
              ${PROJECT_BINARY_DIR}/proto/handlift/v1/handlift.grpc.pb.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/handlift/v1 COMPONENT client)
install(FILES ${PROJECT_SOURCE_DIR}/proto/handlift/v1/handlift.proto
        DESTINATION ${CMAKE_INSTALL_DATADIR}/handlift/proto/handlift/v1 COMPONENT client)

include(CMakePackageConfigHelpers)
set(HANDLIFT_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/handlift)
install(EXPORT handliftTargets NAMESPACE handlift:: DESTINATION ${HANDLIFT_CMAKE_DIR}
        COMPONENT client)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/handliftConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/handliftConfig.cmake INSTALL_DESTINATION ${HANDLIFT_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/handliftConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/handliftConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/handliftConfigVersion.cmake
        DESTINATION ${HANDLIFT_CMAKE_DIR} COMPONENT client)
