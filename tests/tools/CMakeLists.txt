# Tests of tools/sim (the MuJoCo simulation and the corpus writers).
rold_add_test(sim_tfds_writer_test SOURCES sim_tfds_writer_test.cc LIBS rold_sim_tfds nlohmann_json::nlohmann_json LABEL tools)
rold_add_test(sim_embodiment_test SOURCES sim_embodiment_test.cc LIBS rold_sim LABEL tools)
rold_add_test(sim_task_test SOURCES sim_task_test.cc LIBS rold_sim LABEL tools)
rold_add_test(sim_renderer_test SOURCES sim_renderer_test.cc LIBS rold_sim ${OpenCV_LIBS} LABEL tools)
rold_add_test(sim_corpus_test SOURCES sim_corpus_test.cc LIBS rold_sim rold_ingest nlohmann_json::nlohmann_json LABEL tools)
rold_add_test(sim_robomimic_test SOURCES sim_robomimic_test.cc LIBS rold_sim rold_ingest HDF5::HDF5 nlohmann_json::nlohmann_json LABEL tools)
target_compile_definitions(sim_robomimic_test PRIVATE ROLD_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
include(${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists_tsne.cmake)
# The benches' clocks and order statistics (tools/bench).
rold_add_test(bench_timing_test SOURCES bench_timing_test.cc LIBS rold_bench_internal LABEL tools)
# Closed-loop evaluation (tools/eval); builds a tiny downstream + ingest fixture once.
rold_add_test(eval_test SOURCES eval_test.cc LIBS rold_eval rold_sim rold_ingest rold_trainer rold_shards LABEL tools)
rold_add_test(experiment_test SOURCES experiment_test.cc LIBS rold_experiment rold_normalize LABEL tools)
target_compile_definitions(experiment_test PRIVATE ROLD_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_compile_definitions(eval_test PRIVATE ROLD_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# rold diagnose (tools/eval/src/diagnose.cc); builds its own tiny downstream + ingest fixture once.
rold_add_test(diagnose_test SOURCES diagnose_test.cc LIBS rold_eval_internal rold_sim rold_ingest rold_trainer rold_shards HDF5::HDF5 LABEL tools)
target_compile_definitions(diagnose_test PRIVATE ROLD_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
