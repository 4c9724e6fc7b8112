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
  PRIVATE_DEPS JPEG::JPEG
)
# area_downscale's passes are compiled for several instruction sets (target_clones, an
# AVX-512 version); no FMA contraction keeps their results identical. GCC 12 warns falsely
# inside its own AVX-512 headers.
set_source_files_properties(src/image.cc PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-Wno-maybe-uninitialized")
