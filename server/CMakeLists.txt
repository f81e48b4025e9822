# handlift_server_lib: the service (tests run it in-process); handlift-server:
# the binary. A thin adapter over handlift_core: proto <-> core conversion in
# convert.cc only.
handlift_unoptimised_when_sanitized()
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(SQLite3 REQUIRED GLOBAL)  # GLOBAL: tests/server inspect the database

add_library(handlift_server_lib
  config.cc
  convert.cc
  log.cc
  metrics.cc
  pose_pool.cc
  profile_store.cc
  server.cc
  service.cc
  session.cc
  session_registry.cc
  sqlite_profile_store.cc
  timer.cc
  worker_pool.cc)
target_include_directories(handlift_server_lib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(handlift_server_lib
  PUBLIC handlift_proto handlift_core gRPC::grpc++ gRPC::grpc++_reflection
         prometheus-cpp::core prometheus-cpp::pull
         absl::status absl::statusor absl::strings absl::synchronization absl::time
         absl::any_invocable absl::hash
  PRIVATE SQLite::SQLite3 handlift_warnings)

add_executable(handlift-server main.cc)
target_link_libraries(handlift-server PRIVATE handlift_server_lib absl::synchronization handlift_warnings)
install(TARGETS handlift-server RUNTIME DESTINATION bin)
