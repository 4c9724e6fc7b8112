# server/: DDS contract (idl/rold.idl, PROTOCOL.md), QoS and security configuration, the
# service and the client library. Cyclone DDS is linked only here.
idlc_generate(TARGET rold_server_idl FILES ${CMAKE_CURRENT_SOURCE_DIR}/idl/rold.idl)

rold_add_library(rold_server
  SOURCES
    src/participant.cc
    src/catalog.cc
    src/service.cc
    src/fetch.cc
    src/encode.cc
    src/latents.cc
    src/act.cc
    src/client.cc
    src/security.cc
  PUBLIC_DEPS rold_shards rold_trainer CycloneDDS::ddsc
  PRIVATE_DEPS rold_server_idl OpenSSL::Crypto nlohmann_json::nlohmann_json Threads::Threads
)
# The generated rold.h (types and descriptors) is part of the public contract; rold.c is
# compiled once, into rold_server.
target_include_directories(rold_server PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
