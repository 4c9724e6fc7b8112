# tools/experiment: `rold experiment`, the paper's Table 1 as one resumable matrix of
# (method, task, quality, seed) cells: data, pre-training, fine-tuning, closed-loop evaluation.
rold_add_library(rold_experiment
  SOURCES
    src/config.cc
    src/horizon.cc
    src/report.cc
    src/run.cc
  PUBLIC_DEPS rold_trainer rold_shards nlohmann_json::nlohmann_json
  PRIVATE_DEPS rold_eval rold_sim rold_ingest rold_tsne
)
