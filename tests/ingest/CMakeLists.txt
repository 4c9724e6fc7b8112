rold_add_test(ingest_tfds_test SOURCES tfds_test.cc LIBS rold_ingest rold_sim_tfds ${OpenCV_LIBS} ZLIB::ZLIB LABEL ingest)
# The pipeline test also opens its output with the trainer's window sampler: what training
# sees of a dimension the ingest masks.
rold_add_test(ingest_pipeline_test SOURCES pipeline_test.cc LIBS rold_ingest rold_trainer rold_sim_tfds ${OpenCV_LIBS} ZLIB::ZLIB LABEL ingest)
rold_add_test(ingest_robomimic_test SOURCES robomimic_test.cc LIBS rold_ingest rold_sim_tfds ${OpenCV_LIBS} ZLIB::ZLIB HDF5::HDF5 LABEL ingest)
target_compile_definitions(ingest_robomimic_test PRIVATE ROLD_TEST_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../..")
rold_add_test(ingest_registry_test SOURCES registry_test.cc LIBS rold_ingest LABEL ingest)
target_compile_definitions(ingest_registry_test PRIVATE ROLD_TEST_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../..")
rold_add_test(ingest_skill_test SOURCES skill_test.cc LIBS rold_ingest_internal LABEL ingest)
# The merge test reads the resume states and derives the sections the way the ingest does
# (commit.h, state.h): white-box.
rold_add_test(ingest_merge_test SOURCES merge_test.cc LIBS rold_ingest_internal rold_sim_tfds ${OpenCV_LIBS} ZLIB::ZLIB LABEL ingest)
