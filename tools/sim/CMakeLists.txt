# tools/sim: the MuJoCo simulation (embodiments, tasks, scripted experts, closed-loop
# environment, offscreen rendering) and the writers of the synthetic corpora.

# The TFDS-layout writer alone, without MuJoCo: the ingest tests' fixtures, the fuzz seeds
# and `rold bench ingest` write their inputs with it.
rold_add_library(rold_sim_tfds
  SOURCES
    src/tfds_writer.cc
  PUBLIC_DEPS rold_shards
  PRIVATE_DEPS nlohmann_json::nlohmann_json
)

add_library(rold_sim STATIC
  src/embodiment.cc
  src/scene.cc
  src/task.cc
  src/task_common.cc
  src/tasks_motion.cc
  src/tasks_pick.cc
  src/tasks_fixtures.cc
  src/tasks_assembly.cc
  src/tasks_bin.cc
  src/renderer.cc
  src/env.cc
  src/rollout.cc
  src/corpus.cc
  src/robomimic.cc
)
target_include_directories(rold_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(rold_sim
  PUBLIC rold_options rold_shards rold_sim_tfds Eigen3::Eigen mujoco::mujoco
  PRIVATE HDF5::HDF5 PkgConfig::OSMESA ${OpenCV_LIBS} nlohmann_json::nlohmann_json Threads::Threads)
