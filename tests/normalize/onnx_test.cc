// The onnx:PATH image encoder, on a tiny ONNX model this test writes byte by byte
// (ModelProto with one GlobalAveragePool node), so no model file is shipped.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "rold/normalize/encoder.h"

namespace rold::normalize {
namespace {

std::string varint(uint64_t v) {
  std::string s;
  while (v >= 0x80) {
    s.push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  s.push_back(static_cast<char>(v));
  return s;
}
std::string field_varint(int num, uint64_t v) { return varint(static_cast<uint64_t>(num) << 3) + varint(v); }
std::string field_bytes(int num, const std::string& b) { return varint((static_cast<uint64_t>(num) << 3) | 2) + varint(b.size()) + b; }

// ValueInfoProto {name, type: tensor_type {elem_type FLOAT, shape dims}}.
std::string value_info(const std::string& name, const std::vector<int64_t>& dims) {
  std::string shape;
  for (int64_t d : dims) shape += field_bytes(1, field_varint(1, static_cast<uint64_t>(d)));
  std::string tensor_type = field_varint(1, 1) + field_bytes(2, shape);
  return field_bytes(1, name) + field_bytes(2, field_bytes(1, tensor_type));
}

std::string tiny_model() {
  std::string node = field_bytes(1, "x") + field_bytes(2, "y") + field_bytes(3, "pool") + field_bytes(4, "GlobalAveragePool");
  std::string graph = field_bytes(1, node) + field_bytes(2, "tiny") + field_bytes(11, value_info("x", {1, 3, 224, 224})) +
                      field_bytes(12, value_info("y", {1, 3, 1, 1}));
  std::string opset = field_bytes(1, "") + field_varint(2, 13);
  return field_varint(1, 7) + field_bytes(2, "rold-test") + field_bytes(7, graph) + field_bytes(8, opset);
}

TEST(OnnxEncoder, RunsAUserModelThroughCvDnn) {
  std::string path = (std::filesystem::temp_directory_path() / ("rold_tiny_" + std::to_string(::getpid()) + ".onnx")).string();
  std::ofstream(path, std::ios::binary) << tiny_model();
  auto enc = make_image_encoder("onnx:" + path);
  ASSERT_TRUE(enc.ok()) << enc.status().to_string();
  EXPECT_EQ((*enc)->dim(), 3);
  EXPECT_EQ((*enc)->name(), "onnx:" + path);
  cv::Mat img(100, 120, CV_8UC3, cv::Scalar(10, 20, 30));  // BGR
  std::vector<float> out(3);
  ASSERT_TRUE((*enc)->encode(img, out.data()).ok());
  // RGB order in [0, 1], averaged over the image: (30, 20, 10) / 255.
  EXPECT_NEAR(out[0], 30 / 255.0, 1e-4);
  EXPECT_NEAR(out[1], 20 / 255.0, 1e-4);
  EXPECT_NEAR(out[2], 10 / 255.0, 1e-4);
  std::filesystem::remove(path);
}

TEST(OnnxEncoder, BadModelIsAnError) {
  std::string path = (std::filesystem::temp_directory_path() / ("rold_bad_" + std::to_string(::getpid()) + ".onnx")).string();
  std::ofstream(path, std::ios::binary) << "not a model";
  auto enc = make_image_encoder("onnx:" + path);
  ASSERT_FALSE(enc.ok());
  EXPECT_EQ(enc.status().file(), path);
  EXPECT_EQ(enc.status().code(), StatusCode::kDataError);
  std::filesystem::remove(path);
  EXPECT_EQ(make_image_encoder("resnet").status().message(),
            "unknown image encoder 'resnet' (expected builtin, builtin:SEED, trained:PATH or onnx:PATH)");
}

}  // namespace
}  // namespace rold::normalize
