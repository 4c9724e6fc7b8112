rold_add_test(ingest_tfds_writer_test SOURCES tfds_writer_test.cc LIBS rold_ingest LABEL ingest)
rold_add_test(ingest_tfds_test SOURCES tfds_test.cc LIBS rold_ingest ${OpenCV_LIBS} ZLIB::ZLIB LABEL ingest)
rold_add_test(ingest_pipeline_test SOURCES pipeline_test.cc LIBS rold_ingest ${OpenCV_LIBS} ZLIB::ZLIB LABEL ingest)
