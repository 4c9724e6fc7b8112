# tools/eval: closed-loop evaluation of a trained policy in the MuJoCo downstream tasks
# (rold eval): Env observations -> the inputs ingest + the window sampler train on; and
# `rold diagnose`: where a RoLD policy fails (its ATA's reconstructions, replayed; its LPG's samples).
rold_add_library(rold_eval
  SOURCES
    src/eval.cc
    src/diagnose.cc
  PUBLIC_DEPS rold_sim rold_trainer rold_normalize rold_shards nlohmann_json::nlohmann_json
  PRIVATE_DEPS rold_ingest ${OpenCV_LIBS}
)
