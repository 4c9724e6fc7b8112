# tests/reliability: the fault and hostile-input campaign of issue 17 (docs/reliability.md),
# label reliability (`ctest -L reliability`, a few minutes on 2 cores). The longer runs are
# the scripts' own options (ROLD_FAULT_KILLS, ROLD_TEST_SEED; run_campaign.sh).
#
#   faults_test.py          kill -9 of ingest and training, at random moments and at the named
#                           points of their write protocols (ROLD_FAULT, shards/fault.h); disk
#                           full and read-only output
#   hostile_test.py         the hostile-input corpus of files: TFRecord, Example, features.json,
#                           dataset_info.json, robomimic HDF5, registry, training config, checkpoints
#   hostile_requests_test   the corpus of server requests (GoogleTest, one test per request)
#   flood_test              the server under load: K flooder processes (flooder.cc) send 10,000
#                           malformed and oversized requests while a good client acts

rold_add_test(hostile_requests_test SOURCES hostile_requests_test.cc changed_under_server_test.cc
  LIBS rold_server rold_trainer rold_shards nlohmann_json::nlohmann_json LABEL reliability)
# server/server_testing.h names the independent participant of tests/server (not run here).
target_compile_definitions(hostile_requests_test PRIVATE
  ROLD_INDEPENDENT_PARTICIPANT="$<TARGET_FILE:independent_participant>")

# The flooding processes of flood_test: plain DDS over server/PROTOCOL.md's types.
add_executable(flooder flooder.cc)
target_link_libraries(flooder PRIVATE rold_options rold_server nlohmann_json::nlohmann_json)
# It measures latency: RUN_SERIAL, so that ctest -j does not put other tests beside it.
add_executable(flood_test flood_test.cc)
target_link_libraries(flood_test PRIVATE rold_options rold_server rold_trainer rold_shards
  nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main)
target_include_directories(flood_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(flood_test PRIVATE ROLD_FLOODER="$<TARGET_FILE:flooder>"
  ROLD_INDEPENDENT_PARTICIPANT="$<TARGET_FILE:independent_participant>")
add_dependencies(flood_test flooder)
gtest_discover_tests(flood_test DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
                     PROPERTIES LABELS reliability RUN_SERIAL TRUE TIMEOUT 240
                     ENVIRONMENT "ROLD_BINARY=$<TARGET_FILE:rold>;ROLD_SOURCE_DIR=${PROJECT_SOURCE_DIR}")

if(NOT Python3_EXECUTABLE)
  message(STATUS "tests/reliability: no python3, only the request corpus")
  return()
endif()
# The interpreter tests/cli found (itself, not a pyenv shim).
get_directory_property(ROLD_REL_PYTHON DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/../cli DEFINITION ROLD_CLI_PYTHON)

# One ctest test per case of each script, from the script's own --list (so that a case added
# there is a test here), after the script's fixture.
foreach(script faults hostile)
  set(path ${CMAKE_CURRENT_SOURCE_DIR}/${script}_test.py)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${path})
  execute_process(COMMAND ${ROLD_REL_PYTHON} ${path} --list OUTPUT_VARIABLE listed RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${path} --list failed")
  endif()
  string(STRIP "${listed}" listed)
  string(REPLACE "\n" ";" listed "${listed}")
  set(driver ${ROLD_REL_PYTHON} ${path} --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/${script}-work)
  add_test(NAME reliability.${script}.fixture COMMAND ${driver} --make-fixture)
  set_tests_properties(reliability.${script}.fixture PROPERTIES LABELS reliability
                       FIXTURES_SETUP rold_reliability_${script} TIMEOUT 300)
  foreach(case IN LISTS listed)
    add_test(NAME reliability.${script}.${case} COMMAND ${driver} ${case})
    set_tests_properties(reliability.${script}.${case} PROPERTIES LABELS reliability
                         FIXTURES_REQUIRED rold_reliability_${script} TIMEOUT 600)
  endforeach()
endforeach()
