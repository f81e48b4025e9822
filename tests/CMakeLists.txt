# One folder per area; each adds its own GoogleTest executables.

# The tests' own code is built for compile speed: what they measure and
# assert on is the libraries', built as the build type says. -O1 in the
# Release build, -O0 in the sanitizer build (whose libraries are -O1); a
# test whose own code does heavy work (a reference solver) says so with
# handlift_heavy_test_code and gets -O1 in both. This takes the suite's two
# builds about a minute less (docs/performance.md, "The suite's time").
if(HANDLIFT_SANITIZE)
  set(HANDLIFT_TEST_CODE_OPT -O0)
else()
  set(HANDLIFT_TEST_CODE_OPT -O1)
endif()
function(handlift_test_code target)
  target_compile_options(${target} PRIVATE ${HANDLIFT_TEST_CODE_OPT})
endfunction()
function(handlift_heavy_test_code target)
  # After handlift_test_code's flag on the command line, so this one wins.
  target_compile_options(${target} PRIVATE -O1)
  # The tests' precompiled header is built with the other flag: unusable here.
  set_target_properties(${target} PROPERTIES DISABLE_PRECOMPILE_HEADERS ON)
endfunction()

# Sanitizer builds run the same code several times slower (the calibrator
# ~100x): waits for work to finish scale by HANDLIFT_TEST_TIME_SCALE. No
# accuracy or latency assertion uses it.
if(HANDLIFT_SANITIZE)
  set(HANDLIFT_TEST_TIME_SCALE 4)
else()
  set(HANDLIFT_TEST_TIME_SCALE 1)
endif()
function(handlift_test_definitions target)
  target_compile_definitions(${target} PRIVATE HANDLIFT_SHARED_DIR="${HANDLIFT_SHARED_DIR}"
                                               HANDLIFT_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                               HANDLIFT_TEST_TIME_SCALE=${HANDLIFT_TEST_TIME_SCALE})
endfunction()

# The headers most test files parse (GoogleTest, Eigen, abseil; for the
# service's tests gRPC and the generated code too: 3-5 s of each test file's
# compile), precompiled once per build and reused by every test target:
# handlift_test_pch for all, handlift_service_test_pch for the directories
# that set HANDLIFT_TEST_PCH_TARGET to it (those whose tests link gRPC). Built with
# the flags and definitions the tests get, as GCC uses a precompiled header
# only then (a test whose flags differ, handlift_heavy_test_code's, goes
# without).
option(HANDLIFT_TEST_PCH "Precompile the headers the tests share (off for clang-based tools)" ON)
set(pch_headers <gtest/gtest.h> <gmock/gmock.h> <Eigen/Core> <Eigen/Geometry>
    <absl/status/status.h> <absl/status/statusor.h> <absl/strings/str_cat.h>
    <absl/synchronization/mutex.h> <absl/time/clock.h> <absl/time/time.h>)
function(handlift_add_test_pch name)
  cmake_parse_arguments(P "" "" "HEADERS;LIBS" ${ARGN})
  add_library(${name} STATIC test_pch.cc)
  handlift_test_code(${name})
  handlift_test_definitions(${name})
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gmock Eigen3::Eigen absl::status
                        absl::statusor absl::strings absl::synchronization absl::time ${P_LIBS}
                        handlift_warnings)
  target_precompile_headers(${name} PRIVATE ${P_HEADERS})
endfunction()
if(HANDLIFT_TEST_PCH)
  handlift_add_test_pch(handlift_test_pch HEADERS ${pch_headers})
endif()
if(HANDLIFT_TEST_PCH AND HANDLIFT_BUILD_SERVICE)
  handlift_add_test_pch(handlift_service_test_pch
                        HEADERS ${pch_headers} <grpcpp/grpcpp.h> <handlift/v1/handlift.grpc.pb.h>
                        LIBS handlift_proto gRPC::grpc++)
endif()
set(HANDLIFT_TEST_PCH_TARGET handlift_test_pch)

# handlift_add_test(NAME SOURCES... LIBS ...) builds a test and registers it with CTest.
function(handlift_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)  # the shared helpers
  handlift_test_code(${name})
  handlift_test_definitions(${name})
  if(HANDLIFT_TEST_PCH)
    target_precompile_headers(${name} REUSE_FROM ${HANDLIFT_TEST_PCH_TARGET})
  endif()
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock handlift_warnings)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

foreach(area core io tools server client bench)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    if(area STREQUAL "server" OR area STREQUAL "client")
      if(NOT HANDLIFT_BUILD_SERVICE)
        continue()
      endif()
    endif()
    add_subdirectory(${area})
  endif()
endforeach()
