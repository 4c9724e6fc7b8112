# rold_add_fuzz_targets(SOURCES <abs paths> INCLUDES <dirs> [LIBFUZZER] [REPLAY_LIBS ...])
# Shared by tests/fuzz/CMakeLists.txt (the project build) and tests/fuzz/standalone (the
# tiny clang build the fuzz.libfuzzer test and tests/reliability/fuzz_hours.sh make). SOURCES
# are the parsers' own sources (ROLD_FUZZ_PARSER_SOURCES below, under the source root),
# INCLUDES their public include folders (ROLD_FUZZ_INCLUDES):
#   LIBFUZZER: <target>_fuzz, real libFuzzer binaries; the target and SOURCES compiled with
#              -fsanitize=fuzzer(-no-link),address,undefined (clang only).
#   always:    <target>_fuzz_replay, the target + fuzz_driver.cc + the seed corpora.
set(ROLD_FUZZ_DIR ${CMAKE_CURRENT_LIST_DIR})
set(ROLD_FUZZ_TARGETS record_reader example_parser features_json tfds_episode
                      safetensors latents_csv registry run_config robomimic)
set(ROLD_FUZZ_SEEDS_record_reader record_seeds)
set(ROLD_FUZZ_SEEDS_example_parser example_seeds)
set(ROLD_FUZZ_SEEDS_features_json features_json_seeds)
set(ROLD_FUZZ_SEEDS_tfds_episode tfds_episode_seeds)
set(ROLD_FUZZ_SEEDS_safetensors safetensors_seeds)
set(ROLD_FUZZ_SEEDS_latents_csv latents_csv_seeds)
set(ROLD_FUZZ_SEEDS_registry registry_seeds)
set(ROLD_FUZZ_SEEDS_run_config run_config_seeds)
set(ROLD_FUZZ_SEEDS_robomimic robomimic_seeds)
set(ROLD_FUZZ_SEED_SOURCES ${ROLD_FUZZ_DIR}/seed_corpus.cc ${ROLD_FUZZ_DIR}/tfds_seeds.cc ${ROLD_FUZZ_DIR}/file_seeds.cc
                           ${ROLD_FUZZ_DIR}/config_seeds.cc ${ROLD_FUZZ_DIR}/robomimic_seeds.cc)
# What the targets reach, relative to the source root: the parsers, what they call, and the
# TFDS writer the seeds are made with.
set(ROLD_FUZZ_PARSER_SOURCES
    shards/src/status.cc shards/src/crc32c.cc shards/src/file_io.cc shards/src/record.cc shards/src/example.cc
    shards/src/episode.cc shards/src/synthetic.cc shards/src/safetensors.cc shards/src/json_fields.cc
    shards/src/utf8.cc shards/src/yaml_tree.cc
    normalize/src/action.cc normalize/src/rotation.cc
    ingest/src/tfds.cc ingest/src/registry.cc ingest/src/robomimic.cc
    trainer/src/run_config.cc trainer/src/model_config.cc trainer/src/model_kind.cc
    tools/tsne/src/latents_csv.cc tools/sim/src/tfds_writer.cc)
set(ROLD_FUZZ_INCLUDES shards/include normalize/include ingest/include trainer/include tools/tsne/include
                       tools/sim/include)

function(rold_add_fuzz_targets)
  cmake_parse_arguments(ARG "LIBFUZZER" "" "SOURCES;INCLUDES;REPLAY_LIBS;EXTRA_OPTIONS" ${ARGN})
  if(ARG_LIBFUZZER)
    set(san -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
    add_library(rold_fuzz_parsers OBJECT ${ARG_SOURCES} ${ROLD_FUZZ_SEED_SOURCES})
    target_include_directories(rold_fuzz_parsers PUBLIC ${ARG_INCLUDES} ${ROLD_FUZZ_DIR} ${ROLD_FUZZ_DIR}/..)
    target_link_libraries(rold_fuzz_parsers PUBLIC nlohmann_json::nlohmann_json ZLIB::ZLIB yaml-cpp HDF5::HDF5
                                                  Eigen3::Eigen)
    target_compile_options(rold_fuzz_parsers PUBLIC ${san} ${ARG_EXTRA_OPTIONS} PRIVATE -fsanitize=fuzzer-no-link)
    target_link_options(rold_fuzz_parsers PUBLIC ${san})
    foreach(t IN LISTS ROLD_FUZZ_TARGETS)
      add_executable(${t}_fuzz ${ROLD_FUZZ_DIR}/${t}_fuzz.cc)
      target_link_libraries(${t}_fuzz PRIVATE rold_fuzz_parsers)
      target_compile_options(${t}_fuzz PRIVATE -fsanitize=fuzzer)
      target_link_options(${t}_fuzz PRIVATE -fsanitize=fuzzer)
    endforeach()
  endif()
  if(NOT ARG_LIBFUZZER)  # the seeds, compiled once for every replay driver
    add_library(rold_fuzz_seeds STATIC ${ROLD_FUZZ_SEED_SOURCES})
    target_include_directories(rold_fuzz_seeds PUBLIC ${ROLD_FUZZ_DIR} ${ROLD_FUZZ_DIR}/..)
    target_link_libraries(rold_fuzz_seeds PUBLIC ${ARG_REPLAY_LIBS})
  endif()
  foreach(t IN LISTS ROLD_FUZZ_TARGETS)
    add_executable(${t}_fuzz_replay ${ROLD_FUZZ_DIR}/${t}_fuzz.cc ${ROLD_FUZZ_DIR}/fuzz_driver.cc)
    if(ARG_LIBFUZZER)  # same sanitized objects, no libFuzzer main
      target_link_libraries(${t}_fuzz_replay PRIVATE rold_fuzz_parsers)
    else()
      target_link_libraries(${t}_fuzz_replay PRIVATE rold_fuzz_seeds)
    endif()
    target_compile_definitions(${t}_fuzz_replay PRIVATE ROLD_FUZZ_SEEDS=${ROLD_FUZZ_SEEDS_${t}}
                               ROLD_FUZZ_FRAMED=$<STREQUAL:${t},record_reader>)
  endforeach()
endfunction()
