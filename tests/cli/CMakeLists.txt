# tests/cli: end-to-end tests of the `rold` binary (label cli). One ctest test per case of
# cli_test.py; corruptions are made by the script, outside the project, and located with
# the independent decoder tfrecord_decode.py (stdlib-only TFRecord + tf.train.Example).

# Without Python, at least the version and usage contract of the binary.
add_test(NAME cli.version_plain COMMAND rold --version)
set_tests_properties(cli.version_plain PROPERTIES LABELS cli PASS_REGULAR_EXPRESSION "^rold ${PROJECT_VERSION}\n$")
add_test(NAME cli.no_command_is_usage_error COMMAND rold)
set_tests_properties(cli.no_command_is_usage_error PROPERTIES LABELS cli WILL_FAIL TRUE)

if(NOT Python3_EXECUTABLE)
  message(STATUS "tests/cli: no python3, only the plain cli tests")
  return()
endif()

# The interpreter itself, not a wrapper (a pyenv shim costs a second per start).
execute_process(COMMAND ${Python3_EXECUTABLE} -c "import sys; print(sys.executable)"
                OUTPUT_VARIABLE ROLD_CLI_PYTHON OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE rc)
if(NOT rc EQUAL 0 OR NOT EXISTS "${ROLD_CLI_PYTHON}")
  set(ROLD_CLI_PYTHON ${Python3_EXECUTABLE})
endif()
set(ROLD_CLI_WORK ${CMAKE_CURRENT_BINARY_DIR}/work)
set(ROLD_CLI_DRIVER ${ROLD_CLI_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py
    --rold $<TARGET_FILE:rold> --work ${ROLD_CLI_WORK} --version ${PROJECT_VERSION})

# The pristine demo set the cases copy (each case also makes it itself when run alone).
add_test(NAME cli.fixture COMMAND ${ROLD_CLI_DRIVER} --make-fixture)
set_tests_properties(cli.fixture PROPERTIES LABELS cli FIXTURES_SETUP rold_cli_demo_set TIMEOUT 120)

set(ROLD_CLI_CASES
  version help_root help_commands usage_errors missing_inputs
  demo_verify_decode inspect_episode_matches_decoder
  corrupt_length_bitflip corrupt_length_high_bit corrupt_header_crc corrupt_payload
  corrupt_payload_first_and_last_byte corrupt_footer_crc forged_bad_example
  truncate_at_every_boundary truncate_inside_header truncate_inside_payload appended_garbage
  removed_shard removed_index index_bitflip
  manifest_edit_unsealed manifest_edit_resealed_crc manifest_edit_resealed_size
  manifest_edit_resealed_episodes manifest_names_missing_file
  unlisted_shard verify_all_lists_every_problem decoder_detects_corruption)
foreach(case IN LISTS ROLD_CLI_CASES)
  add_test(NAME cli.${case} COMMAND ${ROLD_CLI_DRIVER} ${case})
  set_tests_properties(cli.${case} PROPERTIES LABELS cli FIXTURES_REQUIRED rold_cli_demo_set TIMEOUT 120)
endforeach()

# Every case of the script is registered above (a case added there but not here fails).
add_test(NAME cli.cases_registered
         COMMAND ${CMAKE_COMMAND} -DPYTHON=${ROLD_CLI_PYTHON} -DSCRIPT=${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py
                 "-DCASES=${ROLD_CLI_CASES}" -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cases.cmake)
set_tests_properties(cli.cases_registered PROPERTIES LABELS cli)

# `rold train` as a process: kill -9 and resume with identical losses, SIGTERM, bad configs
# (train_test.py). The fixture is a tiny simulated corpus, ingested.
set(ROLD_TRAIN_DRIVER ${ROLD_CLI_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/train_test.py
    --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/train-work)
add_test(NAME cli.train_fixture COMMAND ${ROLD_TRAIN_DRIVER} --make-fixture)
set_tests_properties(cli.train_fixture PROPERTIES LABELS cli FIXTURES_SETUP rold_train_shards TIMEOUT 300)
foreach(case kill9_resume_gives_identical_losses sigterm_writes_a_checkpoint_and_exits_zero bad_configs_name_the_key
             second_train_on_a_running_run_is_refused killed_run_lock_is_taken_over_and_resumes
             demo_runs_the_main_job)
  add_test(NAME cli.train.${case} COMMAND ${ROLD_TRAIN_DRIVER} ${case})
  set_tests_properties(cli.train.${case} PROPERTIES LABELS cli FIXTURES_REQUIRED rold_train_shards TIMEOUT 900)
endforeach()

# `rold experiment` as a process (experiment_test.py): the smoke configuration end to end, kept
# cells, --only runs merging into one results.json, SIGKILL and resume giving the same cells; the
# horizon study (each h trained, its latents drawn); the CI guard (ci-guard.yaml): RoLD's and
# DP's success on drawer must stay above a measured floor.
set(ROLD_EXPERIMENT_DRIVER ${ROLD_CLI_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/experiment_test.py
    --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/experiment-work --configs ${PROJECT_SOURCE_DIR}/configs)
foreach(case smoke_experiment_writes_every_cell_and_resumes_after_sigkill policy_path_keeps_its_success_floor
             horizon_study_trains_each_h_and_draws_its_latents single_task_mode_fine_tunes_one_policy_per_task
             bad_configuration_names_the_key trained_encoder_all_views_ema_latent_scale_and_prediction_reach_every_method)
  add_test(NAME cli.experiment.${case} COMMAND ${ROLD_EXPERIMENT_DRIVER} ${case})
  set_tests_properties(cli.experiment.${case} PROPERTIES LABELS cli TIMEOUT 1200)
endforeach()

# `rold ingest` against an independent computation (ingest_test.py, issue #3): RLDS subsets of
# both OXE schema families written by the script's own TFRecord/Example writer, the unified
# actions, masks, drops and normalization recomputed from docs/registry.md and compared value
# by value (read back with tfrecord_decode.py), damaged sources, finished outputs re-run.
set(ROLD_INGEST_DRIVER ${ROLD_CLI_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/ingest_test.py
    --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/ingest-work)
add_test(NAME cli.ingest_fixture COMMAND ${ROLD_INGEST_DRIVER} --make-fixture)
set_tests_properties(cli.ingest_fixture PROPERTIES LABELS cli FIXTURES_SETUP rold_ingest_sources TIMEOUT 120)
set(ROLD_INGEST_CASES
  actions_match_independent_computation normalization_matches_exact_percentiles checks_fail_on_perturbations
  corrupt_payload_bitflip_is_a_counted_drop truncated_shard_is_a_counted_drop lost_data_exits_5_unless_allowed
  features_json_that_does_not_parse_is_a_whole_run_error dataset_info_that_does_not_parse_is_a_whole_run_error
  missing_listed_shard_is_a_whole_run_error finished_output_survives_changed_and_damaged_inputs
  rerun_of_finished_ingest_changes_nothing finished_output_refuses_same_size_damage
  sim_corpus_is_read_by_an_independent_rlds_reader second_ingest_on_a_running_output_is_refused
  merge_of_separate_ingests_equals_one_run)
foreach(case IN LISTS ROLD_INGEST_CASES)
  add_test(NAME cli.ingest.${case} COMMAND ${ROLD_INGEST_DRIVER} ${case})
  set_tests_properties(cli.ingest.${case} PROPERTIES LABELS cli FIXTURES_REQUIRED rold_ingest_sources TIMEOUT 120)
endforeach()
add_test(NAME cli.ingest.cases_registered
         COMMAND ${CMAKE_COMMAND} -DPYTHON=${ROLD_CLI_PYTHON} -DSCRIPT=${CMAKE_CURRENT_SOURCE_DIR}/ingest_test.py
                 "-DCASES=${ROLD_INGEST_CASES}" -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cases.cmake)
set_tests_properties(cli.ingest.cases_registered PROPERTIES LABELS cli)

# `rold diagnose` as a process (diagnose_test.py): lift demos with seeds, ingested, a tiny ATA
# trained a few steps; the ATA figures and the replay in --json, and two errors.
set(ROLD_DIAGNOSE_DRIVER ${ROLD_CLI_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/diagnose_test.py
    --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/diagnose-work --configs ${PROJECT_SOURCE_DIR}/configs)
add_test(NAME cli.diagnose.ata_replay_figures_and_errors COMMAND ${ROLD_DIAGNOSE_DRIVER} ata_replay_figures_and_errors)
set_tests_properties(cli.diagnose.ata_replay_figures_and_errors PROPERTIES LABELS cli TIMEOUT 300)
