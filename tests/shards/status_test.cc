#include "rold/shards/status.h"

#include <gtest/gtest.h>

namespace rold {
namespace {

TEST(Status, OkByDefault) {
  Status s;
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.to_string(), "ok");
}

TEST(Status, NamesFileOffsetAndKey) {
  Status s = data_loss("corrupted record payload").at_file("a/shard-00000.tfrecord").at_offset(1234).at_key("steps/action");
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_EQ(s.to_string(), "a/shard-00000.tfrecord: offset 1234: key 'steps/action': corrupted record payload");
  EXPECT_STREQ(status_code_name(s.code()), "data_loss");
}

Result<int> half(int x) {
  if (x % 2) return invalid_argument("odd");
  return x / 2;
}
Status use(int x, int* out) {
  ROLD_ASSIGN_OR_RETURN(*out, half(x));
  return {};
}

TEST(Result, PropagatesValueOrStatus) {
  int v = 0;
  EXPECT_TRUE(use(8, &v).ok());
  EXPECT_EQ(v, 4);
  Status s = use(7, &v);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "odd");
}

}  // namespace
}  // namespace rold
