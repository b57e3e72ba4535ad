# C++ client of the SRE service (/v1): msgpack-c (C API) + libcurl, both packaged by Debian/Ubuntu:
#   apt-get install cmake g++ pkg-config libcurl4-openssl-dev libmsgpack-c-dev   (Debian 13 / Ubuntu 24.04)
#   apt-get install cmake g++ pkg-config libcurl4-openssl-dev libmsgpack-dev     (Debian 12)
cmake_minimum_required(VERSION 3.16)
project(sre_client LANGUAGES CXX VERSION 0.1.0)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(PkgConfig REQUIRED)
# msgpack-c's pkg-config name is msgpack-c since 6.0 (Debian 13) and msgpack before (Debian 12).
pkg_search_module(MSGPACK REQUIRED IMPORTED_TARGET msgpack-c msgpack)
find_package(CURL REQUIRED)

add_library(sre_client STATIC sre_client.cpp)
target_include_directories(sre_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sre_client PUBLIC PkgConfig::MSGPACK CURL::libcurl)
target_compile_options(sre_client PRIVATE -Wall -Wextra -Wpedantic)

add_executable(sre_client_demo main.cpp)
target_link_libraries(sre_client_demo PRIVATE sre_client)
target_compile_options(sre_client_demo PRIVATE -Wall -Wextra -Wpedantic)
