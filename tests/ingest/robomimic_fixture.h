// HDF5 writing helpers for robomimic fixtures made by code: tests/ingest/robomimic_test.cc
// (files on disk) and tests/fuzz/robomimic_seeds.cc (file images in memory).
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <string>
#include <vector>

namespace rold::testing {

// dcpl: H5P_DEFAULT, or one without object times (the fuzz seeds: the same bytes every run).
inline void h5_write_dataset(hid_t group, const char* name, hid_t type, std::vector<hsize_t> dims, const void* data,
                             hid_t dcpl = H5P_DEFAULT) {
  hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  hid_t ds = H5Dcreate2(group, name, type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
  H5Dclose(ds);
  H5Sclose(space);
}

// A scalar string attribute, fixed-length (NUL-terminated) or variable-length.
inline void h5_write_string_attr(hid_t obj, const char* name, const std::string& value, bool variable = false) {
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, variable ? H5T_VARIABLE : value.size() + 1);
  hid_t space = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(obj, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  const char* p = value.c_str();
  if (variable)
    H5Awrite(a, type, &p);
  else
    H5Awrite(a, type, p);
  H5Aclose(a);
  H5Sclose(space);
  H5Tclose(type);
}

// A scalar 64-bit integer attribute (a demo's num_samples).
inline void h5_write_int_attr(hid_t obj, const char* name, long long value) {
  hid_t space = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(obj, name, H5T_NATIVE_LLONG, space, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, H5T_NATIVE_LLONG, &value);
  H5Aclose(a);
  H5Sclose(space);
}

// A mask/<key> list of demo names: fixed-length NUL-padded strings (robomimic's own files) or
// variable-length ones (h5py's default for str).
inline void h5_write_mask(hid_t group, const char* name, const std::vector<std::string>& demos, bool variable = false,
                          hid_t dcpl = H5P_DEFAULT) {
  hid_t type = H5Tcopy(H5T_C_S1);
  if (variable) {
    H5Tset_size(type, H5T_VARIABLE);
    std::vector<const char*> ptrs;
    for (const auto& d : demos) ptrs.push_back(d.c_str());
    h5_write_dataset(group, name, type, {demos.size()}, ptrs.data(), dcpl);
  } else {
    size_t len = 0;
    for (const auto& d : demos) len = std::max(len, d.size());
    std::string buf(len * demos.size(), '\0');
    for (size_t i = 0; i < demos.size(); ++i) demos[i].copy(buf.data() + i * len, demos[i].size());
    H5Tset_size(type, len);
    H5Tset_strpad(type, H5T_STR_NULLPAD);
    h5_write_dataset(group, name, type, {demos.size()}, buf.data(), dcpl);
  }
  H5Tclose(type);
}

}  // namespace rold::testing
