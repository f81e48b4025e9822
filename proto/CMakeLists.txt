# handlift_proto: the service's messages and gRPC stubs (handlift.v1) plus the
# standard grpc.health.v1 client stubs. Include as
#   #include "handlift/v1/handlift.grpc.pb.h"
#   #include "grpc/health/v1/health.grpc.pb.h"
# Debian's protobuf has no CMake config: FindProtobuf + protobuf_generate.
# No APPEND_PATH on purpose: with the import root proto/, the generated files
# keep their package path (handlift/v1/...), so includes name the package.
# GLOBAL: server/ and client/ link handlift_proto and see the same imported targets.
handlift_unoptimised_when_sanitized()
find_package(Protobuf REQUIRED GLOBAL)
find_package(gRPC CONFIG REQUIRED GLOBAL)

set(HANDLIFT_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/handlift/v1/handlift.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)

add_library(handlift_proto ${HANDLIFT_PROTOS})
add_library(handlift::proto ALIAS handlift_proto)
set_target_properties(handlift_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(handlift_proto PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(handlift_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

protobuf_generate(TARGET handlift_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET handlift_proto LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
