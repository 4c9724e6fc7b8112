# trainer/: Eigen numeric core (layers as forward/backward pairs), models (ATA, LPG,
# baselines), diffusion (DDPM, DDIM, SUNDIALS ODE sampler), optimizer, safetensors
# checkpoints.
rold_add_library(rold_trainer
  SOURCES
    src/tensor.cc
    src/layers.cc
    src/encoder_net.cc
    src/encoder_train.cc
    src/encoder_probe.cc
    src/blocks.cc
    src/model_kind.cc
    src/model_config.cc
    src/models.cc
    src/diffusion.cc
    src/optim.cc
    src/checkpoint.cc
    src/team.cc
    src/infer.cc
    src/policy.cc
    src/train.cc
    src/data.cc
    src/checkpoint_dir.cc
    src/run_config.cc
    src/run.cc
  PUBLIC_DEPS rold_shards Eigen3::Eigen
  PRIVATE_DEPS rold_normalize SUNDIALS::cvode_shared SUNDIALS::sunnonlinsolfixedpoint_shared SUNDIALS::nvecserial_shared nlohmann_json::nlohmann_json yaml-cpp
)

# The kernels are only as fast as the vector units Eigen may use: build the trainer for the
# machine it runs on (AVX-512 here) unless a portable binary is wanted.
# OpenMP threads in Eigen's GEMM are opt-in: on a shared, loaded machine its barriers made
# small products 20x slower (a d=32 training step: 1.6 ms single-threaded, 30 ms with 2 OpenMP
# threads at load 12), so tests and the default build stay single-threaded.
option(ROLD_TRAINER_NATIVE "Compile the trainer with -march=native" ON)
if(ROLD_TRAINER_NATIVE)
  # GCC 12 reports false -Wmaybe-uninitialized inside its own avx512fintrin.h when Eigen's
  # AVX-512 packet code is inlined (GCC bug 105593); silence only that, only here.
  target_compile_options(rold_trainer PRIVATE -march=native $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
endif()
option(ROLD_TRAINER_OPENMP "Let Eigen's matrix products use OpenMP threads" OFF)
if(ROLD_TRAINER_OPENMP)
  find_package(OpenMP REQUIRED)
  target_link_libraries(rold_trainer PUBLIC OpenMP::OpenMP_CXX)
endif()

# Large matrix products through the system BLAS (Debian: OpenBLAS via the libblas.so
# alternative) instead of Eigen's own GEMM: EIGEN_USE_BLAS is private to the trainer's
# sources, the only translation units that instantiate Eigen products.
option(ROLD_TRAINER_BLAS "Hand Eigen's large products to the system BLAS" ON)
if(ROLD_TRAINER_BLAS)
  find_package(BLAS REQUIRED)
  target_compile_definitions(rold_trainer PRIVATE EIGEN_USE_BLAS)
  target_link_libraries(rold_trainer PRIVATE BLAS::BLAS)
endif()
