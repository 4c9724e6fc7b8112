# tests/fuzz: fuzz targets for the parsers of untrusted bytes (label fuzz): TFRecord framing,
# tf.train.Example, TFDS features.json and the Example -> episode decoder, safetensors,
# latents.csv, the subset registry, the training configuration, robomimic HDF5.
#  * always: <target>_fuzz_replay = target + fuzz_driver.cc (seed corpus made by code +
#    20k deterministic mutations), run by ctest, so every build exercises the parsers;
#  * -DROLD_FUZZ=ON with clang: the real libFuzzer binaries <target>_fuzz (ASan + UBSan);
#  * fuzz.libfuzzer: when clang++ exists, builds tests/fuzz/standalone with clang under
#    this build dir and runs each libFuzzer target for a short bounded time.
include(${CMAKE_CURRENT_SOURCE_DIR}/fuzz_targets.cmake)

# The parsers' own sources, for the sanitized libFuzzer objects (fuzz_targets.cmake).
list(TRANSFORM ROLD_FUZZ_PARSER_SOURCES PREPEND ${PROJECT_SOURCE_DIR}/ OUTPUT_VARIABLE parser_sources)
list(TRANSFORM ROLD_FUZZ_INCLUDES PREPEND ${PROJECT_SOURCE_DIR}/ OUTPUT_VARIABLE parser_includes)

set(libfuzzer)
if(ROLD_FUZZ)
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    set(libfuzzer LIBFUZZER)
  else()
    message(WARNING "ROLD_FUZZ=ON needs clang (the compiler is ${CMAKE_CXX_COMPILER_ID}); "
                    "only the replay drivers are built")
  endif()
endif()
rold_add_fuzz_targets(${libfuzzer} SOURCES ${parser_sources} INCLUDES ${parser_includes}
                      REPLAY_LIBS rold_ingest rold_sim_tfds rold_trainer rold_tsne rold_shards ZLIB::ZLIB
                                  HDF5::HDF5)
if(TARGET rold_fuzz_seeds)
  target_link_libraries(rold_fuzz_seeds PRIVATE rold_options)
endif()
foreach(t IN LISTS ROLD_FUZZ_TARGETS)
  if(TARGET rold_fuzz_parsers)
    target_link_libraries(rold_fuzz_parsers PUBLIC rold_options)
  else()
    target_link_libraries(${t}_fuzz_replay PRIVATE rold_options)
  endif()
  # The Example parser is cheap per input, so it gets more mutations than the record reader;
  # the YAML parsers and HDF5 (libhdf5 opens every input) are dearer.
  set(iterations 20000)
  if(t STREQUAL "example_parser" OR t STREQUAL "tfds_episode")
    set(iterations 100000)
  elseif(t STREQUAL "registry" OR t STREQUAL "run_config")
    set(iterations 10000)
  elseif(t STREQUAL "robomimic")
    # Not more: a mutation between 500 and 1000 of the default seed is a file on which libhdf5
    # itself hangs (a variable-length string in a corrupt global heap; tests/fuzz/known/,
    # docs/reliability.md).
    set(iterations 500)
  endif()
  # The corpus kept in the repository (tests/fuzz/corpus/<target>/: inputs that reached new
  # code in the long runs, and every input that crashed a parser) is replayed and mutated too.
  # robomimic's kept inputs are replayed, not mutated: they are corrupt HDF5 files, and the
  # replay's mutations of them reach libhdf5's own hangs (a 500-mutation replay of the corpus
  # the fuzzing hour of 2026-12-25 merged hung past ctest's 120 s).
  set(kept)
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    set(how --corpus)
    if(t STREQUAL "robomimic")
      set(how --replay)
    endif()
    set(kept ${how} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
  endif()
  add_test(NAME fuzz.${t}_replay COMMAND ${t}_fuzz_replay --iterations ${iterations} --max-seconds 40 ${kept})
  set_tests_properties(fuzz.${t}_replay PROPERTIES LABELS fuzz TIMEOUT 120)
endforeach()

# The server's request handlers, without DDS transport (server_requests_fuzz.cc): the replay
# driver always; the libFuzzer binary too when the whole project is compiled for it (clang,
# ROLD_FUZZ=ON and ROLD_SANITIZE=address,undefined,fuzzer-no-link, so that the server and the
# trainer are instrumented: tests/fuzz/build_server_fuzz.sh, which fuzz_hours.sh runs).
set(server_fuzz_targets server_requests_fuzz_replay)
add_executable(server_requests_fuzz_replay server_requests_fuzz.cc fuzz_driver.cc)
if(libfuzzer AND ROLD_SANITIZE MATCHES "fuzzer-no-link")
  add_executable(server_requests_fuzz server_requests_fuzz.cc)
  target_link_options(server_requests_fuzz PRIVATE -fsanitize=fuzzer)
  list(APPEND server_fuzz_targets server_requests_fuzz)
endif()
foreach(t IN LISTS server_fuzz_targets)
  # (the driver includes the seeds' headers, which name ingest's: its headers, not the library)
  target_include_directories(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/..
                                          $<TARGET_PROPERTY:rold_ingest,INTERFACE_INCLUDE_DIRECTORIES>)
  target_link_libraries(${t} PRIVATE rold_server_internal rold_trainer rold_shards rold_options)
  target_link_options(${t} PRIVATE -Wl,--wrap=dds_write)  # the replies, captured
  target_compile_definitions(${t} PRIVATE ROLD_FUZZ_SEEDS=server_request_seeds ROLD_FUZZ_FRAMED=0)
endforeach()
set(kept)
if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/corpus/server_requests)
  set(kept --corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/server_requests)
endif()
add_test(NAME fuzz.server_requests_replay COMMAND server_requests_fuzz_replay --iterations 4000 --max-seconds 40 ${kept})
set_tests_properties(fuzz.server_requests_replay PROPERTIES LABELS fuzz TIMEOUT 120)

# The short libFuzzer run in a separate tiny clang build (skipped, exit 77, without clang++).
set(ROLD_FUZZ_SECONDS 10 CACHE STRING "Seconds each libFuzzer target runs in the fuzz.libfuzzer test")
add_test(NAME fuzz.libfuzzer
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/run_libfuzzer.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/clang ${ROLD_FUZZ_SECONDS} ${CMAKE_COMMAND} ${CMAKE_GENERATOR})
# (TIMEOUT: the clang build of nine targets takes 4-8 minutes on 2 shared cores.)
set_tests_properties(fuzz.libfuzzer PROPERTIES LABELS fuzz SKIP_RETURN_CODE 77 TIMEOUT 1500)
