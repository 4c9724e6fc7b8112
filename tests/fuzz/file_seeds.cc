// safetensors_seeds() and latents_csv_seeds(): made with the project's own writers
// (shards::serialize_safetensors, tsne::format_latents_csv) plus valid forms they do not write.
#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "rold/shards/safetensors.h"
#include "rold/tsne/latents_csv.h"
#include "seed_corpus.h"

namespace rold::fuzz {
namespace {

std::string bytes_of(size_t n, uint8_t first) {
  std::string s(n, '\0');
  for (size_t i = 0; i < n; ++i) s[i] = static_cast<char>(first + i);
  return s;
}

std::string le64(uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[i] = static_cast<char>(v >> (8 * i));
  return s;
}

std::string raw_file(const std::string& header, const std::string& data) { return le64(header.size()) + header + data; }

}  // namespace

std::vector<std::string> safetensors_seeds() {
  std::vector<std::string> out;
  const std::string f32 = bytes_of(4 * 6, 1), f64 = bytes_of(8 * 2, 7), i8 = bytes_of(5, 3), bf16 = bytes_of(2 * 4, 9);
  const std::string b = std::string("\x01\x00\x01", 3), u8 = bytes_of(1, 42);
  auto add = [&](const std::vector<shards::TensorRef>& t, const std::map<std::string, std::string>& m) {
    auto s = shards::serialize_safetensors(t, m);
    if (s.ok()) out.push_back(*s);
  };
  add({{"linear.weight", "F32", {2, 3}, f32}}, {});
  add({{"a.weight", "F32", {6}, f32}, {"a.bias", "F64", {2}, f64}, {"emb", "I8", {5}, i8}, {"h", "BF16", {2, 2}, bf16}},
      {{"format", "pt"}, {"producer", "rold"}});
  add({{"scalar", "U8", {}, u8}, {"empty", "F32", {0, 3}, ""}, {"mask", "BOOL", {3}, b}}, {});
  add({{"encoder.conv1.weight", "F32", {1, 2, 3}, f32}},
      {{"config", R"({"kind": "ata", "preset": "tiny", "d_model": 64, "heads": 4, "layers": 2, "latent_dim": 8})"},
       {"format", "pt"}});
  add({}, {{"step", "12"}});
  // Forms our writer does not make: offsets out of name order, no padding, unicode names.
  out.push_back(raw_file(R"({"b":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a":{"dtype":"I64","shape":[1],"data_offsets":[4,12]}})",
                         bytes_of(12, 0)));
  out.push_back(raw_file(R"({"__metadata__":{"k":"v"},"caf\u00e9":{"dtype":"F16","shape":[2],"data_offsets":[0,4]}})",
                         bytes_of(4, 5)));
  return out;
}

std::vector<std::string> latents_csv_seeds() {
  std::vector<std::string> out;
  tsne::LatentsTable t;
  t.dim = 3;
  for (int i = 0; i < 4; ++i) {
    t.subset.push_back(i < 2 ? "lift_ph" : "can,mh");
    t.episode.push_back(static_cast<uint64_t>(i / 2));
    t.step.push_back(static_cast<uint32_t>(i * 16));
    t.skill.push_back(i % 2 ? "pick" : "");
    t.instruction.push_back(i == 3 ? "say \"lift\"\nthen stop" : "lift the cube");
    for (size_t k = 0; k < t.dim; ++k) t.z.push_back(0.25f * static_cast<float>(i) - static_cast<float>(k) + 1e-7f);
  }
  out.push_back(tsne::format_latents_csv(t));
  out.push_back("subset,episode,step,skill,instruction,z0\r\nx,0,0,,,1.5\r\n\r\ny,18446744073709551615,4294967295,s,i,-3e-38\r\n");
  out.push_back("subset,episode,step,skill,instruction,z0,z1\n\"a\"\"b\",1,2,\"\",\"\",0,-0\n");
  return out;
}

}  // namespace rold::fuzz
