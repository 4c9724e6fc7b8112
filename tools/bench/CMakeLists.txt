# tools/bench: the benchmarks behind `rold bench` and their shared clocks and order
# statistics. They drive the other libraries through their public headers only.
rold_add_library(rold_bench
  SOURCES
    src/timing.cc
    src/shards.cc
    src/ingest.cc
    src/model.cc
    src/data.cc
    src/serve.cc
  PUBLIC_DEPS rold_shards rold_trainer
  PRIVATE_DEPS rold_normalize rold_sim_tfds rold_server nlohmann_json::nlohmann_json ${OpenCV_LIBS}
               Threads::Threads
)
