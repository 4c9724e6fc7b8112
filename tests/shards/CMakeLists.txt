rold_add_test(shards_test LABEL shards
  SOURCES
    status_test.cc
    crc32c_test.cc
    dir_lock_test.cc
    record_test.cc
    example_test.cc
    episode_test.cc
    index_test.cc
    manifest_test.cc
    writer_test.cc
    reader_test.cc
    verify_test.cc
    synthetic_test.cc
    safetensors_test.cc
    comm_test.cc
    yaml_tree_test.cc
  LIBS rold_shards yaml-cpp)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/compat/CMakeLists.txt)
  add_subdirectory(compat)
endif()
