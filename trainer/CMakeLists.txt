# trainer/: Eigen numeric core (layers as forward/backward pairs), models (ATA, LPG,
# baselines), diffusion (DDPM, DDIM, SUNDIALS ODE sampler), optimizer, safetensors
# checkpoints.
rold_add_library(rold_trainer
  SOURCES
    src/tensor.cc
    src/layers.cc
    src/blocks.cc
    src/models.cc
    src/diffusion.cc
    src/optim.cc
    src/safetensors.cc
    src/checkpoint.cc
    src/policy.cc
  PUBLIC_DEPS rold_shards Eigen3::Eigen
  PRIVATE_DEPS SUNDIALS::arkode_shared SUNDIALS::nvecserial_shared nlohmann_json::nlohmann_json
)
