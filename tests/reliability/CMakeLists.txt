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

rold_add_test(hostile_requests_test SOURCES hostile_requests_test.cc changed_under_server_test.cc
  LIBS rold_server rold_trainer rold_shards nlohmann_json::nlohmann_json LABEL reliability)
# server/server_testing.h names the independent participant of tests/server (not run here).
target_compile_definitions(hostile_requests_test PRIVATE
  ROLD_INDEPENDENT_PARTICIPANT="$<TARGET_FILE:independent_participant>")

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
