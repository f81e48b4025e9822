# handlift_io: keypoint CSV files, camera and profile JSON (docs/formats.md).
# The only place millimetres (files) meet metres (memory).
handlift_unoptimised_when_sanitized()
find_package(nlohmann_json 3 REQUIRED)
add_library(handlift_io
  src/file.cc
  src/csv.cc
  src/json_doc.cc
  src/camera_json.cc
  src/profile_json.cc)
add_library(handlift::io ALIAS handlift_io)
target_include_directories(handlift_io PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(handlift_io
  PUBLIC handlift_core absl::status absl::statusor absl::strings absl::span
  PRIVATE nlohmann_json::nlohmann_json absl::flat_hash_map absl::str_format handlift_warnings)
