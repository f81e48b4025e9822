#include "flags.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace handlift::tools {
namespace {

using ::testing::HasSubstr;

const std::vector<FlagSpec> kSpec = {{"input"}, {"threads"}, {"sigma"}, {"strict", false}};

TEST(Flags, ParsesBothFormsAndBooleans) {
  absl::StatusOr<Flags> f =
      Flags::Parse({"--input", "a.csv", "--threads=4", "--strict", "--sigma", "0,3,5"}, kSpec);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->Get("input"), "a.csv");
  EXPECT_EQ(*f->Int("threads", 1, 1, 8), 4);
  EXPECT_TRUE(f->Has("strict"));
  EXPECT_FALSE(f->help());
  EXPECT_EQ(*f->DoubleList("sigma", "", 0, 10), (std::vector<double>{0, 3, 5}));
  EXPECT_EQ(*f->Int("missing", 7, 0, 10), 7);
  EXPECT_EQ(f->Get("missing", "dflt"), "dflt");
}

TEST(Flags, UsageErrorsSayWhatIsWrong) {
  struct Case {
    std::vector<std::string> args;
    const char* message;
  };
  const std::vector<Case> cases = {
      {{"--nope"}, "unknown flag --nope"},
      {{"input.csv"}, "unexpected argument 'input.csv'"},
      {{"--input"}, "flag --input needs a value"},
      {{"--input", "--threads", "2"}, "flag --input needs a value"},
      {{"--input="}, "flag --input needs a value"},
      {{"--strict=yes"}, "flag --strict takes no value"},
      {{"--input", "a", "--input", "b"}, "flag --input given twice"},
  };
  for (const Case& c : cases) {
    absl::StatusOr<Flags> f = Flags::Parse(c.args, kSpec);
    ASSERT_FALSE(f.ok()) << c.message;
    EXPECT_THAT(std::string(f.status().message()), HasSubstr(c.message));
  }
}

TEST(Flags, TypedValuesAreChecked) {
  absl::StatusOr<Flags> f = Flags::Parse({"--threads", "x", "--sigma", "1,a"}, kSpec);
  ASSERT_TRUE(f.ok());
  EXPECT_THAT(std::string(f->Int("threads", 1, 1, 8).status().message()),
              HasSubstr("--threads must be an integer, got 'x'"));
  EXPECT_THAT(std::string(f->DoubleList("sigma", "", 0, 10).status().message()),
              HasSubstr("--sigma must be a comma-separated list"));
  f = Flags::Parse({"--threads", "0", "--sigma", "-1"}, kSpec);
  ASSERT_TRUE(f.ok());
  EXPECT_THAT(std::string(f->Int("threads", 1, 1, 8).status().message()),
              HasSubstr("--threads must be in [1, 8], got 0"));
  EXPECT_FALSE(f->DoubleList("sigma", "", 0, 10).ok());
  EXPECT_THAT(std::string(f->Choice("input", "x", {"a", "b"}).status().message()),
              HasSubstr("--input must be a or b, got 'x'"));
  EXPECT_EQ(*f->WordList("input", "fl11,all", {"fl11", "all"}),
            (std::vector<std::string>{"fl11", "all"}));
  EXPECT_FALSE(f->WordList("input", "fl11,some", {"fl11", "all"}).ok());
}

TEST(Flags, Help) {
  absl::StatusOr<Flags> f = Flags::Parse({"--help"}, kSpec);
  ASSERT_TRUE(f.ok());
  EXPECT_TRUE(f->help());
  EXPECT_TRUE(Flags::Parse({"-h"}, kSpec)->help());
}

}  // namespace
}  // namespace handlift::tools
