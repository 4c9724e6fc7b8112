# tools/sim: the MuJoCo simulation (embodiments, tasks, scripted experts, closed-loop
# environment, offscreen rendering) and the writers of the synthetic corpora.
add_library(rold_sim STATIC
  src/embodiment.cc
  src/scene.cc
  src/task.cc
  src/renderer.cc
  src/env.cc
  src/rollout.cc
  src/corpus.cc
  src/robomimic.cc
)
target_include_directories(rold_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(rold_sim
  PUBLIC rold_options rold_shards Eigen3::Eigen mujoco::mujoco
  PRIVATE rold_ingest HDF5::HDF5 PkgConfig::OSMESA ${OpenCV_LIBS} nlohmann_json::nlohmann_json Threads::Threads)
