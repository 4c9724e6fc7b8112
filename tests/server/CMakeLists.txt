rold_add_test(server_test
  SOURCES service_test.cc latents_act_test.cc serve_process_test.cc security_test.cc independent_participant_test.cc
  LIBS rold_server rold_trainer rold_normalize rold_shards nlohmann_json::nlohmann_json
  LABEL server)

# A client written from server/PROTOCOL.md alone: plain C, its own types generated from the
# IDL, Cyclone only (rold_options carries compile flags, no code).
idlc_generate(TARGET independent_participant_idl FILES ${PROJECT_SOURCE_DIR}/server/idl/rold.idl)
add_executable(independent_participant independent/independent_participant.c)
target_link_libraries(independent_participant PRIVATE rold_options independent_participant_idl CycloneDDS::ddsc m)
add_dependencies(server_test independent_participant)
target_compile_definitions(server_test PRIVATE
  ROLD_INDEPENDENT_PARTICIPANT="$<TARGET_FILE:independent_participant>")
