cmake_minimum_required(VERSION 3.25)
project(rold VERSION 0.1.0 DESCRIPTION "Robot latent diffusion: data processing and pre-training"
        LANGUAGES C CXX)

# ---- switches ---------------------------------------------------------------
set(ROLD_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")
option(ROLD_WERROR "Treat warnings as errors" OFF)
option(ROLD_FUZZ "Build libFuzzer targets (needs clang)" OFF)
option(ROLD_BUILD_TESTS "Build the test suite" ON)
option(ROLD_MPI "Build with MPI (data-parallel training across processes) when an MPI library is found" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(cmake/RoldOptions.cmake)
include(cmake/RoldDependencies.cmake)

# ---- libraries, bottom layer first (see docs: architecture) -----------------
add_subdirectory(shards)
add_subdirectory(normalize)
add_subdirectory(ingest)
add_subdirectory(trainer)
add_subdirectory(server)
add_subdirectory(tools)

if(ROLD_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
