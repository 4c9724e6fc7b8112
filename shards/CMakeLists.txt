# shards/: the record format, index, manifest, writer and reader (FORMAT.md), and the few
# primitives every layer uses (Status, file I/O with atomic finalize, typed JSON fields, the
# check of untrusted YAML). No project deps.
rold_add_library(rold_shards
  SOURCES
    src/status.cc
    src/crc32c.cc
    src/file_io.cc
    src/fault.cc
    src/dir_lock.cc
    src/clock.cc
    src/json_fields.cc
    src/record.cc
    src/example.cc
    src/episode.cc
    src/index.cc
    src/manifest.cc
    src/writer.cc
    src/reader.cc
    src/verify.cc
    src/synthetic.cc
    src/safetensors.cc
    src/comm.cc
    src/utf8.cc
    src/yaml_tree.cc
  PUBLIC_DEPS nlohmann_json::nlohmann_json
  PRIVATE_DEPS yaml-cpp
)
# MPI is used by comm.cc alone (its header has no MPI type), so only that file sees it.
if(ROLD_HAVE_MPI)
  set_source_files_properties(src/comm.cc PROPERTIES COMPILE_DEFINITIONS ROLD_HAVE_MPI=1)
  target_link_libraries(rold_shards PRIVATE MPI::MPI_C)
else()
  set_source_files_properties(src/comm.cc PROPERTIES COMPILE_DEFINITIONS ROLD_HAVE_MPI=0)
endif()
