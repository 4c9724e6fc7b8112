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

// One node from x [1, 3, side, side] to y of out_dims.
std::string tiny_model(const std::string& op = "GlobalAveragePool", int side = 224,
                       const std::vector<int64_t>& out_dims = {1, 3, 1, 1}) {
  std::string node = field_bytes(1, "x") + field_bytes(2, "y") + field_bytes(3, "n") + field_bytes(4, op);
  std::string graph = field_bytes(1, node) + field_bytes(2, "tiny") + field_bytes(11, value_info("x", {1, 3, side, side})) +
                      field_bytes(12, value_info("y", out_dims));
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

// A Flatten net returns its input as it got it: the side, the channel order and every
// value's normalization can be read off the output.
TEST(OnnxEncoder, PreprocessingIsConfigurableAndRecorded) {
  std::string path = (std::filesystem::temp_directory_path() / ("rold_flat_" + std::to_string(::getpid()) + ".onnx")).string();
  std::ofstream(path, std::ios::binary) << tiny_model("Flatten", 8, {1, 192});
  const std::string spec = "onnx:" + path + "?size=8&mean=0.485,0.456,0.406&std=0.229,0.224,0.225&order=bgr";
  auto enc = make_image_encoder(spec);
  ASSERT_TRUE(enc.ok()) << enc.status().to_string();
  EXPECT_EQ((*enc)->dim(), 3 * 8 * 8);  // resized to 8 x 8, not cropped or pooled
  EXPECT_EQ((*enc)->name(),
            "onnx:" + path + "?size=8&mean=0.485,0.456,0.406&std=0.229,0.224,0.225&order=bgr&range=1");
  // The recorded name rebuilds the same encoder (what rold eval does from the manifest).
  auto again = make_image_encoder(image_encoder_spec((*enc)->name()).value());
  ASSERT_TRUE(again.ok()) << again.status().to_string();
  EXPECT_EQ((*again)->name(), (*enc)->name());

  cv::Mat img(40, 30, CV_8UC3, cv::Scalar(10, 20, 30));  // BGR, uniform: the resize keeps values
  std::vector<float> out(192), out2(192);
  ASSERT_TRUE((*enc)->encode(img, out.data()).ok());
  ASSERT_TRUE((*again)->encode(img, out2.data()).ok());
  EXPECT_EQ(out, out2);
  const double bgr[3] = {10, 20, 30}, mean[3] = {0.485, 0.456, 0.406}, sd[3] = {0.229, 0.224, 0.225};
  for (int c = 0; c < 3; ++c)
    for (int i = 0; i < 64; ++i) ASSERT_NEAR(out[c * 64 + i], (bgr[c] / 255 - mean[c]) / sd[c], 1e-5) << c << " " << i;

  // range=255 and RGB: values in [0, 255] in R, G, B order, mean subtracted.
  auto raw = make_image_encoder("onnx:" + path + "?size=8&order=rgb&range=255&mean=1,2,3");
  ASSERT_TRUE(raw.ok()) << raw.status().to_string();
  ASSERT_TRUE((*raw)->encode(img, out.data()).ok());
  EXPECT_NEAR(out[0], 30 - 1, 1e-4);
  EXPECT_NEAR(out[64], 20 - 2, 1e-4);
  EXPECT_NEAR(out[128], 10 - 3, 1e-4);
  std::filesystem::remove(path);
}

TEST(OnnxEncoder, BadPreprocessingOptionsAreNamed) {
  const std::string hint = " (expected onnx:PATH?size=S&mean=a,b,c&std=a,b,c&order=rgb|bgr&range=1|255)";
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?size=0").status().message(), "image encoder 'onnx:m.onnx?size=0': size '0'" + hint);
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?mean=1,2").status().message(),
            "image encoder 'onnx:m.onnx?mean=1,2': mean '1,2' is not three numbers" + hint);
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?std=1,0,1").status().message(),
            "image encoder 'onnx:m.onnx?std=1,0,1': std must be positive" + hint);
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?order=rbg").status().message(),
            "image encoder 'onnx:m.onnx?order=rbg': order 'rbg'" + hint);
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?crop=1").status().message(),
            "image encoder 'onnx:m.onnx?crop=1': unknown option 'crop'" + hint);
  EXPECT_EQ(make_image_encoder("onnx:m.onnx?size").status().message(),
            "image encoder 'onnx:m.onnx?size': 'size' is not key=value" + hint);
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
