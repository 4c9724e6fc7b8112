# Proves the set-up: every package of the design card (and the chosen ones) links and
# answers a trivial call, including those whose first real user comes in a later issue.
rold_add_test(setup_test LABEL setup
  SOURCES packages_test.cc
  LIBS Eigen3::Eigen ${OpenCV_LIBS} SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared CycloneDDS::ddsc
       mujoco::mujoco protobuf::libprotobuf HDF5::HDF5 yaml-cpp nlohmann_json::nlohmann_json ZLIB::ZLIB
       OpenSSL::Crypto PkgConfig::OSMESA)
