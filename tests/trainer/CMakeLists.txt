# Trainer tests: gradient checks, fast-vs-naive kernels, models, diffusion, optimizer,
# safetensors, checkpoints and their directory, and equivalence with committed PyTorch fixtures.
rold_add_test(trainer_test
  SOURCES
    layers_test.cc
    encoder_net_test.cc
    encoder_train_test.cc
    encoder_probe_test.cc
    blocks_test.cc
    models_test.cc
    diffusion_test.cc
    optim_test.cc
    checkpoint_test.cc
    checkpoint_dir_test.cc
    torch_equivalence_test.cc
    infer_test.cc
    policy_test.cc
    train_test.cc
    data_test.cc
    run_test.cc
    run_methods_test.cc
  LIBS rold_trainer_internal rold_normalize
  LABEL trainer
)
target_compile_definitions(trainer_test PRIVATE
  ROLD_TRAINER_FIXTURES="${CMAKE_CURRENT_SOURCE_DIR}/fixtures")
