# normalize/: raw -> canonical values (unified action, statistics, image crop/resize, frozen encoders).
# No sources yet (issue: ingest and normalize); the target exists so that higher layers can link it.
add_library(rold_normalize INTERFACE)
target_include_directories(rold_normalize INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(rold_normalize INTERFACE rold_shards Eigen3::Eigen ${OpenCV_LIBS})
