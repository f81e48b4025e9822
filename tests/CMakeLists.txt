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
endfunction()

# handlift_add_test(NAME SOURCES... LIBS ...) builds a test and registers it with CTest.
function(handlift_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  handlift_test_code(${name})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock handlift_warnings)
  # Sanitizer builds run the same code several times slower (the calibrator
  # ~100x): waits for work to finish scale by HANDLIFT_TEST_TIME_SCALE. No
  # accuracy or latency assertion uses it.
  if(HANDLIFT_SANITIZE)
    set(time_scale 4)
  else()
    set(time_scale 1)
  endif()
  target_compile_definitions(${name} PRIVATE HANDLIFT_SHARED_DIR="${HANDLIFT_SHARED_DIR}"
                                             HANDLIFT_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                             HANDLIFT_TEST_TIME_SCALE=${time_scale})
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
