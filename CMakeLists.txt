cmake_minimum_required(VERSION 3.20)
project(graspd VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(GRASPD_BUILD_TESTS "Build the tests" ON)
option(GRASPD_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(GRASPD_FUZZ "Build the libFuzzer target (clang)" OFF)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

add_subdirectory(core)
add_subdirectory(proto)
add_subdirectory(cli)
add_subdirectory(client)
add_subdirectory(server)

if(GRASPD_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

if(GRASPD_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
