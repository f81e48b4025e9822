// handlift-server flags and environment.
#include "server/config.h"

#include <map>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace handlift::server {
namespace {

using ::testing::HasSubstr;

absl::StatusOr<ParsedConfig> Parse(std::vector<std::string> args,
                                   std::map<std::string, std::string> env = {}) {
  return ParseConfig(args, [env](const char* name) -> const char* {
    auto it = env.find(name);
    return it == env.end() ? nullptr : it->second.c_str();
  });
}

TEST(ConfigTest, DefaultsFlagsAndEnvironment) {
  auto d = Parse({});
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->options.listen, "127.0.0.1:50051");
  EXPECT_EQ(d->options.calibration_frames, 120);
  EXPECT_FALSE(d->options.echo);
  EXPECT_FALSE(d->mutex_deadlock_detection);

  auto c = Parse({"--listen=0.0.0.0:6000", "--store", "memory", "--idle-timeout=2m", "--echo",
                  "--max-sessions", "7", "--log-level=debug"},
                 {{"HANDLIFT_STORE", "sqlite:/tmp/x"},
                  {"HANDLIFT_WORKERS", "3"},
                  {"HANDLIFT_LISTEN", "1.2.3.4:1"}});
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->options.listen, "0.0.0.0:6000");  // flag beats environment
  EXPECT_EQ(c->options.store, "memory");
  EXPECT_EQ(c->options.workers, 3);  // environment only
  EXPECT_EQ(c->options.idle_timeout, absl::Minutes(2));
  EXPECT_TRUE(c->options.echo);
  EXPECT_EQ(c->options.max_sessions, 7);
  EXPECT_EQ(c->options.log_level, LogLevel::kDebug);
  EXPECT_TRUE(Parse({"--help"})->help);
  EXPECT_TRUE(Parse({"--mutex-deadlock-detection"})->mutex_deadlock_detection);
  EXPECT_TRUE(d->options.lift_options.track);
  EXPECT_FALSE(Parse({"--track=false"})->options.lift_options.track);
  EXPECT_EQ(Parse({"--track-search-every=5"})->options.lift_options.track_search_every, 5);
  EXPECT_FALSE(Parse({})->options.lift_options.track_tests_palm_flip);
  EXPECT_TRUE(Parse({"--track-palm-flip"})->options.lift_options.track_tests_palm_flip);
  EXPECT_TRUE(d->options.lift_options.defer_periodic_search);
  EXPECT_FALSE(
      Parse({"--defer-periodic-search=false"})->options.lift_options.defer_periodic_search);
  EXPECT_EQ(d->options.calibration_nice, 10);
  EXPECT_EQ(Parse({"--calibration-nice=0"})->options.calibration_nice, 0);
  EXPECT_FALSE(d->options.calibration_idle);
  EXPECT_TRUE(Parse({"--calibration-idle"})->options.calibration_idle);
  EXPECT_EQ(d->options.calibration_idle_promote_after, absl::Seconds(10));
  EXPECT_EQ(Parse({"--calibration-idle-promote-after=2s"})->options.calibration_idle_promote_after,
            absl::Seconds(2));
  EXPECT_EQ(Parse({"--calibration-idle-promote-after=inf"})->options.calibration_idle_promote_after,
            absl::InfiniteDuration());
  EXPECT_TRUE(Parse({}, {{"HANDLIFT_MUTEX_DEADLOCK_DETECTION", "1"}})->mutex_deadlock_detection);
  EXPECT_THAT(UsageText(), HasSubstr("HANDLIFT_METRICS_LISTEN"));
}

TEST(ConfigTest, ErrorsNameTheFlagOrVariable) {
  EXPECT_THAT(Parse({"--max-sessions=lots"}).status().message(),
              HasSubstr("--max-sessions: 'lots'"));
  EXPECT_THAT(Parse({"--idle-timeout=5"}).status().message(), HasSubstr("--idle-timeout"));
  EXPECT_THAT(Parse({"--bogus=1"}).status().message(), HasSubstr("unknown flag --bogus"));
  EXPECT_THAT(Parse({"--listen"}).status().message(), HasSubstr("--listen needs a value"));
  EXPECT_THAT(Parse({"stray"}).status().message(), HasSubstr("unexpected argument 'stray'"));
  EXPECT_THAT(Parse({}, {{"HANDLIFT_ECHO", "maybe"}}).status().message(),
              HasSubstr("HANDLIFT_ECHO"));
  EXPECT_THAT(Parse({"--log-level=loud"}).status().message(), HasSubstr("--log-level"));
}

}  // namespace
}  // namespace handlift::server
