# normalize/: raw -> canonical values (unified action, statistics, image crop/resize, frozen encoders).
rold_add_library(rold_normalize
  SOURCES
    src/rotation.cc
    src/action.cc
    src/sketch.cc
    src/stats.cc
    src/image.cc
    src/encoder.cc
    src/trained_encoder.cc
    src/observation.cc
    src/sections.cc
  PUBLIC_DEPS rold_shards Eigen3::Eigen ${OpenCV_LIBS}
  PRIVATE_DEPS JPEG::JPEG
)
# area_downscale's passes, crop_resize_jpeg's block kernel and the built-in CNN's products are
# compiled for several instruction sets (target_clones or a run-time choice); no FMA
# contraction keeps their results identical. GCC 12 warns falsely inside its own AVX-512
# headers.
set_source_files_properties(src/image.cc src/encoder.cc PROPERTIES COMPILE_OPTIONS
                            "-ffp-contract=off;$<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>")
