# Example apps built against an INSTALLED handlift client package:
#   cmake --install <handlift build> --prefix /opt/handlift --component client
#   cmake -S client/examples -B build-example -DCMAKE_PREFIX_PATH=/opt/handlift
#   cmake --build build-example && build-example/stream_example 127.0.0.1:50051
# tests/client/install_test.sh does exactly this.
cmake_minimum_required(VERSION 3.16)
project(handlift_client_examples LANGUAGES C CXX)

# The client's headers need C++17, not the project's C++20.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_C_STANDARD 11)

find_package(handlift 0.1 REQUIRED)

add_executable(stream_example stream_example.cc)
target_link_libraries(stream_example PRIVATE handlift::client)

# A C program through the shared C ABI library, as an NDK or Unity app would.
add_executable(stream_example_c stream_example_c.c)
target_link_libraries(stream_example_c PRIVATE handlift::client_c)
