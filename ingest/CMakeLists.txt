# ingest/: source readers (TFDS/RLDS, robomimic HDF5), subset registry, streaming pipeline.
rold_add_library(rold_ingest
  SOURCES
    src/tfds.cc
    src/registry.cc
    src/robomimic.cc
    src/units.cc
    src/state.cc
    src/episode.cc
    src/skill.cc
    src/stages.cc
    src/commit.cc
    src/pipeline.cc
    src/merge.cc
    src/partition.cc
  PUBLIC_DEPS rold_normalize rold_shards
  PRIVATE_DEPS yaml-cpp HDF5::HDF5 ZLIB::ZLIB Threads::Threads
)
