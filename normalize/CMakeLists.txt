# normalize/: raw -> canonical values (unified action, statistics, image crop/resize, frozen encoders).
rold_add_library(rold_normalize
  SOURCES
    src/rotation.cc
    src/action.cc
    src/sketch.cc
    src/stats.cc
    src/image.cc
    src/encoder.cc
  PUBLIC_DEPS rold_shards Eigen3::Eigen ${OpenCV_LIBS}
)
