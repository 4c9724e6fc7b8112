# tools/: the `rold` binary (main + command modules) and the libraries only tools use
# (the MuJoCo simulation under tools/sim, t-SNE and plots, closed-loop evaluation under
# tools/eval, the benchmarks under tools/bench). Nothing depends on tools/.
foreach(lib sim tsne eval bench experiment)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${lib}/CMakeLists.txt)
    add_subdirectory(${lib})
  endif()
endforeach()

add_executable(rold
  src/main.cc
  src/cmd_shards.cc
  src/cmd_demo.cc
  src/cmd_synth.cc
  src/cmd_bench.cc
  src/cmd_ingest.cc
  src/cmd_merge.cc
  src/cmd_sim.cc
  src/cmd_serve.cc
  src/cmd_tsne.cc
  src/cmd_eval.cc
  src/cmd_diagnose.cc
  src/cmd_train.cc
  src/cmd_experiment.cc
  src/cmd_encoder.cc
)
target_link_libraries(rold PRIVATE rold_shards rold_ingest rold_trainer rold_sim CLI11::CLI11 ${OpenCV_LIBS})
target_link_libraries(rold PRIVATE rold_server rold_tsne rold_eval rold_bench rold_experiment yaml-cpp)
# `rold demo` falls back to the source tree's configs/ when run from elsewhere.
target_compile_definitions(rold PRIVATE ROLD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
