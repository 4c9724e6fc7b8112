# trainer/: Eigen numeric core, models, diffusion, checkpoints, training daemon.
# No sources yet (issue: numeric core and models).
add_library(rold_trainer INTERFACE)
target_include_directories(rold_trainer INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(rold_trainer INTERFACE rold_normalize rold_shards Eigen3::Eigen
                      SUNDIALS::cvode_shared SUNDIALS::arkode_shared)
