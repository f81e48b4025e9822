cmake_minimum_required(VERSION 3.25)
project(handlift VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HANDLIFT_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(HANDLIFT_BUILD_TESTS "Build the GoogleTest suite" ON)
option(HANDLIFT_BUILD_BENCH "Build Google Benchmark programs" ON)
# The measuring programs no test runs: lift_bench, calibrate_bench,
# lift_vs_ceres, server_rtt_probe. The sanitizer pass of scripts/test.sh
# leaves them out (nothing would exercise their instrumented code).
option(HANDLIFT_BUILD_MEASUREMENT_PROGRAMS "Build the measuring programs no test runs" ON)
option(HANDLIFT_BUILD_SERVICE "Build proto/, server/ and client/ (needs gRPC)" ON)

# Warnings are errors for our own code only (targets add handlift_warnings).
add_library(handlift_warnings INTERFACE)
target_compile_options(handlift_warnings INTERFACE -Wall -Wextra -Werror)

if(HANDLIFT_SANITIZE)
  # UBSan's alignment, null and vptr checks are left out: on Eigen's
  # fixed-size code they double the compile time and the run time of the
  # sanitizer pass (measured: lifter.cc 56 s -> 26 s to compile, a lift
  # 1.6 -> 0.8 ms), while a null dereference still stops the run under
  # ASan (SEGV with a stack) and x86-64 does not fault on misalignment.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=alignment,null,vptr
                      -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  # GCC 12 at -O1 with the sanitizers reports maybe-uninitialized inside
  # Eigen's own out-of-line product temporaries (AssignEvaluator.h), a false
  # positive of the instrumented code; the Release build keeps the warning
  # as an error, so our code is still checked for it.
  target_compile_options(handlift_warnings INTERFACE -Wno-maybe-uninitialized)
endif()
# In the sanitizer build only the numerical code (core/, the Ceres lifter)
# is optimised, as the tests run it for minutes; the directories that call
# this (I/O, CLI, proto, service, client, load tools) are -O0 there, which
# compiles them in 34-52 % less time (docs/performance.md, session 32) and
# is fast enough for what their tests do. No effect on other builds.
macro(handlift_unoptimised_when_sanitized)
  if(HANDLIFT_SANITIZE)
    add_compile_options(-O0)  # after CMAKE_CXX_FLAGS_<CONFIG> on the command line: it wins
  endif()
endmacro()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(absl REQUIRED)

enable_testing()
if(HANDLIFT_BUILD_TESTS)
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# Where tests and tools find ../shared (skip cleanly when absent).
set(HANDLIFT_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "Path to the shared material")

add_subdirectory(core)
add_subdirectory(io)
add_subdirectory(tools/ceres)  # handlift_ceres, the reference lifter (before its users)
add_subdirectory(tools)
if(HANDLIFT_BUILD_SERVICE)
  add_subdirectory(proto)
  add_subdirectory(server)
  add_subdirectory(client)
endif()
if(HANDLIFT_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(HANDLIFT_BUILD_BENCH)
  add_subdirectory(bench)
endif()
