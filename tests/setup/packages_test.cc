#include <gtest/gtest.h>

#include <cstring>

#include <Eigen/Dense>
#include <cvode/cvode.h>
#include <dds/dds.h>
#include <google/protobuf/stubs/common.h>
#include <hdf5.h>
#include <mujoco/mujoco.h>
#include <nvector/nvector_serial.h>
#include <openssl/evp.h>
#include <sundials/sundials_context.h>
#include <yaml-cpp/yaml.h>
#include <zlib.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

namespace {

TEST(Packages, Eigen) {
  Eigen::Matrix2f a;
  a << 1, 2, 3, 4;
  EXPECT_FLOAT_EQ((a * a.inverse())(0, 0), 1.0f);
}

TEST(Packages, OpenCvEncodesAndDecodesJpeg) {
  cv::Mat img(16, 16, CV_8UC3, cv::Scalar(10, 20, 30));
  std::vector<uchar> buf;
  ASSERT_TRUE(cv::imencode(".jpg", img, buf));
  cv::Mat back = cv::imdecode(buf, cv::IMREAD_COLOR);
  EXPECT_EQ(back.rows, 16);
}

TEST(Packages, SundialsContextAndVector) {
  SUNContext ctx = nullptr;
  ASSERT_EQ(SUNContext_Create(nullptr, &ctx), 0);
  N_Vector v = N_VNew_Serial(3, ctx);
  ASSERT_NE(v, nullptr);
  N_VConst(2.0, v);
  EXPECT_DOUBLE_EQ(N_VDotProd(v, v), 12.0);
  N_VDestroy(v);
  SUNContext_Free(&ctx);
}

TEST(Packages, CycloneDdsParticipantOnLoopbackOnly) {
  // Loopback only, no multicast: tests never send traffic off the machine.
  const char* config =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
      "<AllowMulticast>false</AllowMulticast></General></Domain></CycloneDDS>";
  dds_entity_t domain = dds_create_domain(77, config);
  ASSERT_GT(domain, 0) << dds_strretcode(domain);
  dds_entity_t participant = dds_create_participant(77, nullptr, nullptr);
  ASSERT_GT(participant, 0) << dds_strretcode(participant);
  EXPECT_EQ(dds_delete(participant), DDS_RETCODE_OK);
  EXPECT_EQ(dds_delete(domain), DDS_RETCODE_OK);
}

TEST(Packages, MujocoSteps) {
  char error[256] = "";
  const char* xml = "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>";
  mjVFS vfs;
  mj_defaultVFS(&vfs);
  ASSERT_EQ(mj_makeEmptyFileVFS(&vfs, "ball.xml", static_cast<int>(strlen(xml))), 0);
  std::memcpy(vfs.filedata[vfs.nfile - 1], xml, strlen(xml));
  mjModel* m = mj_loadXML("ball.xml", &vfs, error, sizeof error);
  ASSERT_NE(m, nullptr) << error;
  mjData* d = mj_makeData(m);
  for (int i = 0; i < 100; ++i) mj_step(m, d);
  EXPECT_LT(d->qpos[2], 0.0);  // it fell
  mj_deleteData(d);
  mj_deleteModel(m);
  mj_deleteVFS(&vfs);
  EXPECT_GE(mj_version(), 220);
}

TEST(Packages, ProtobufHdf5YamlJsonZlibOpenSsl) {
  EXPECT_GE(GOOGLE_PROTOBUF_VERSION, 3021000);
  unsigned maj = 0, min = 0, rel = 0;
  ASSERT_GE(H5get_libversion(&maj, &min, &rel), 0);
  EXPECT_EQ(maj, 1u);
  EXPECT_EQ(YAML::Load("a: [1, 2]")["a"][1].as<int>(), 2);
  EXPECT_EQ(nlohmann::json::parse("{\"x\": 3}")["x"], 3);
  EXPECT_STRNE(zlibVersion(), "");
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned len = 0;
  ASSERT_EQ(EVP_Digest("abc", 3, md, &len, EVP_sha256(), nullptr), 1);
  EXPECT_EQ(md[0], 0xba);  // SHA-256("abc") = ba7816bf...
}

}  // namespace
