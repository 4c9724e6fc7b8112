# A tiny clang-only build of the parsers' fuzz targets (made by tests/fuzz/run_libfuzzer.sh):
# the sources the parsers need, compiled with libFuzzer + ASan + UBSan, and nothing else of
# the project, so that it builds quickly and whatever state other folders are in.
cmake_minimum_required(VERSION 3.25)
project(rold_fuzz_clang LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(ROLD_SOURCE_DIR "" CACHE PATH "The rold source tree")
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "this build is for clang's libFuzzer; configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
find_package(nlohmann_json 3.11 REQUIRED)
find_package(ZLIB REQUIRED)

include(${CMAKE_CURRENT_LIST_DIR}/../fuzz_targets.cmake)
set(sources)
foreach(f status crc32c file_io record example episode synthetic)  # what the targets reach
  list(APPEND sources ${ROLD_SOURCE_DIR}/shards/src/${f}.cc)
endforeach()
list(APPEND sources ${ROLD_SOURCE_DIR}/ingest/src/tfds.cc ${ROLD_SOURCE_DIR}/tools/sim/src/tfds_writer.cc)
rold_add_fuzz_targets(LIBFUZZER SOURCES ${sources}
                      INCLUDES ${ROLD_SOURCE_DIR}/shards/include ${ROLD_SOURCE_DIR}/ingest/include
                               ${ROLD_SOURCE_DIR}/tools/sim/include
                      EXTRA_OPTIONS -O1 -gline-tables-only -Wall -Wextra -Wpedantic)
