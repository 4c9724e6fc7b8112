# tests/shards/compat: rold's shards checked by decoders that share no code with it —
# libprotobuf (classes generated from our own copy of TF's example.proto/feature.proto)
# and a TFRecord framing reader with its own bitwise CRC-32C, written in the test.
add_library(rold_compat_tf_example STATIC)
protobuf_generate(TARGET rold_compat_tf_example LANGUAGE cpp APPEND_PATH
                  PROTOS ${CMAKE_CURRENT_SOURCE_DIR}/feature.proto ${CMAKE_CURRENT_SOURCE_DIR}/example.proto
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
# Generated code: no project warning flags on it, and its headers included as system headers.
target_include_directories(rold_compat_tf_example SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(rold_compat_tf_example PUBLIC protobuf::libprotobuf)

rold_add_test(shards_compat_test LABEL compat
  SOURCES example_compat_test.cc
  LIBS rold_shards rold_compat_tf_example nlohmann_json::nlohmann_json)
