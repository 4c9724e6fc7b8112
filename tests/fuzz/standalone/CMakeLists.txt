# A tiny clang-only build of the parsers' fuzz targets (made by tests/fuzz/run_libfuzzer.sh):
# the sources the parsers need, compiled with libFuzzer + ASan + UBSan, and nothing else of
# the project, so that it builds quickly and whatever state other folders are in.
cmake_minimum_required(VERSION 3.25)
project(rold_fuzz_clang LANGUAGES C CXX)  # C: FindHDF5 compiles a C probe
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(ROLD_SOURCE_DIR "" CACHE PATH "The rold source tree")
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "this build is for clang's libFuzzer; configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
find_package(nlohmann_json 3.11 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(Eigen3 REQUIRED NO_MODULE)

include(${CMAKE_CURRENT_LIST_DIR}/../fuzz_targets.cmake)
list(TRANSFORM ROLD_FUZZ_PARSER_SOURCES PREPEND ${ROLD_SOURCE_DIR}/ OUTPUT_VARIABLE sources)
list(TRANSFORM ROLD_FUZZ_INCLUDES PREPEND ${ROLD_SOURCE_DIR}/ OUTPUT_VARIABLE includes)
rold_add_fuzz_targets(LIBFUZZER SOURCES ${sources} INCLUDES ${includes}
                      EXTRA_OPTIONS -O1 -gline-tables-only -Wall -Wextra -Wpedantic)
# The scripts run what this build made.
string(REPLACE ";" "\n" targets "${ROLD_FUZZ_TARGETS}")
file(WRITE ${CMAKE_BINARY_DIR}/targets.txt "${targets}\n")
