# tools/bench: the benchmarks behind `rold bench` and their shared clocks and order
# statistics. They drive the other libraries through their public headers only.
rold_add_library(rold_bench
  SOURCES
    src/timing.cc
    src/model.cc
  PUBLIC_DEPS rold_shards
  PRIVATE_DEPS rold_trainer
)
