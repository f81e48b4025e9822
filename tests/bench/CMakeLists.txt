# Tests of bench/ and its reference lifter: the Ceres lifter (tools/ceres)
# and a short handlift-loadgen smoke run against a spawned handlift-server.
handlift_add_test(ceres_lifter_test SOURCES ceres_lifter_test.cc LIBS handlift_ceres handlift_core)
