# One folder per area; each adds its own GoogleTest executables.
# handlift_add_test(NAME SOURCES... LIBS ...) builds a test and registers it with CTest.
function(handlift_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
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
