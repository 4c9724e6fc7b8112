# Tests mirror the sources: tests/<folder>/<file>_test.cc for <folder>/src/<file>.cc.
include(GoogleTest)

# rold_add_test(NAME SOURCES ... LIBS ...): one GoogleTest binary, its tests registered with
# ctest when they run (not at build time), labelled with the folder it tests.
function(rold_add_test name)
  cmake_parse_arguments(ARG "" "LABEL" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE rold_options ${ARG_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
                       PROPERTIES LABELS "${ARG_LABEL}"
                       ENVIRONMENT "ROLD_BINARY=$<TARGET_FILE:rold>;ROLD_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endfunction()

foreach(area setup shards normalize ingest trainer server tools cli fuzz bench mpi reliability)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    add_subdirectory(${area})
  endif()
endforeach()
