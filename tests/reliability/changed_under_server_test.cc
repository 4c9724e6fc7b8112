// Files changed under a running server (issue 17 item 3, last point): a served checkpoint's
// model file damaged in place after the catalog checked it, before the next scan. The server
// must not serve the changed bytes under the catalogued checksum: a fetch gets ERR_IO naming
// the file; a model not yet loaded is not loaded; a change that keeps size and mtime is
// caught by the SHA-256 (at the load, and by the client at the end of a fetch).
#include <sys/stat.h>
#include <utime.h>

#include <string>

#include <gtest/gtest.h>

#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;  // NOLINT: the server fixtures

void flip_byte(const std::string& path, uint64_t at) {
  std::string bytes = shards::read_file(path).value();
  bytes[at] ^= 0x01;
  FILE* f = std::fopen(path.c_str(), "r+b");  // in place: the same inode, size kept
  ASSERT_TRUE(f);
  std::fseek(f, 0, SEEK_SET);
  std::fwrite(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
}

struct Served {
  std::string root, id, model;
  explicit Served(const std::string& tag) : root(temp_dir(tag)) {
    id = make_checkpoint(root, "run", 1, 3, tiny_config());
    model = root + "/" + id + "/model.safetensors";
  }
};

ServiceOptions no_rescan(const std::string& root, const DdsOptions& dds) {
  ServiceOptions o = server_options(root, dds);
  o.rescan_ms = 600000;  // the change stays unseen by the catalog for the whole test
  return o;
}

EncodeInput one_window() {
  auto cfg = tiny_config();
  EncodeInput in;
  in.batch = 1;
  in.actions.assign(size_t(cfg.h) * cfg.A, 0.25f);
  in.img.assign(size_t(cfg.n_img) * cfg.F, 0.5f);
  return in;
}

TEST(ChangedUnderServer, ModelDamagedInPlaceIsNotFetchedNorLoaded) {
  Served s("changed");
  DdsOptions dds = test_dds("changed");
  ServerThread server(no_rescan(s.root, dds));
  auto client = connect_client(dds, "changed");
  ASSERT_TRUE(client);
  auto before = client->raw_fetch(s.id, "model.safetensors", 0, 1);
  ASSERT_TRUE(before.ok());
  EXPECT_EQ(before.value().first, rold_dds_ERR_OK) << before.value().second;

  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // a later mtime than the scan's
  flip_byte(s.model, 5000);
  auto fetched = client->raw_fetch(s.id, "model.safetensors", 0, 1);
  ASSERT_TRUE(fetched.ok());
  EXPECT_EQ(fetched.value().first, rold_dds_ERR_IO);
  const uint64_t size = fs::file_size(s.model);
  EXPECT_EQ(fetched.value().second, s.model + ": changed since it was catalogued (" + std::to_string(size) +
                                        " bytes, catalogued " + std::to_string(size) +
                                        "); not served until the catalog has checked it again");
  auto encoded = client->encode(s.id, one_window());
  ASSERT_FALSE(encoded.ok());
  EXPECT_EQ(encoded.status().message().rfind("IO: cannot load model: " + s.model + ": changed since it was catalogued", 0),
            0u)
      << encoded.status().message();
  std::printf("fetch: %s\nencode: %s\n", fetched.value().second.c_str(), encoded.status().message().c_str());
}

TEST(ChangedUnderServer, AChangeThatKeepsSizeAndMtimeIsCaughtByTheChecksum) {
  Served s("changed-mtime");
  struct stat st {};
  ASSERT_EQ(::stat(s.model.c_str(), &st), 0);
  DdsOptions dds = test_dds("changed-mtime");
  ServerThread server(no_rescan(s.root, dds));
  auto client = connect_client(dds, "changed-mtime");
  ASSERT_TRUE(client);
  ASSERT_TRUE(client->checkpoints().ok());
  flip_byte(s.model, 5000);
  struct timespec times[2] = {st.st_atim, st.st_mtim};  // the scan's mtime put back
  ASSERT_EQ(::utimensat(AT_FDCWD, s.model.c_str(), times, 0), 0);

  auto encoded = client->encode(s.id, one_window());
  ASSERT_FALSE(encoded.ok());
  EXPECT_NE(encoded.status().message().find(s.model + ": changed since it was catalogued (sha256 "), std::string::npos)
      << encoded.status().message();
  // The fetch's per-chunk check is a stat; the client's SHA-256 of the whole file refuses it.
  const std::string out = temp_dir("changed-mtime-out") + "/model.safetensors";
  auto fetched = client->fetch(s.id, "model.safetensors", out);
  ASSERT_FALSE(fetched.ok());
  EXPECT_NE(fetched.status().message().find("fetch: sha256 of model.safetensors is "), std::string::npos)
      << fetched.status().message();
  EXPECT_FALSE(fs::exists(out));
  std::printf("encode: %s\nfetch: %s\n", encoded.status().message().c_str(), fetched.status().message().c_str());
}

}  // namespace
}  // namespace rold::server
