rold_add_test(ingest_tfds_writer_test SOURCES tfds_writer_test.cc LIBS rold_ingest LABEL ingest)
