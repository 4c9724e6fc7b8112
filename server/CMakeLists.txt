# server/: DDS contract, service and client library. Cyclone DDS is linked only here.
# No sources yet (issue: the DDS server).
add_library(rold_server INTERFACE)
target_include_directories(rold_server INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(rold_server INTERFACE rold_trainer CycloneDDS::ddsc)
