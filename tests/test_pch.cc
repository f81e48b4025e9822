// Compiled only to make the tests' precompiled header (tests/CMakeLists.txt,
// handlift_test_pch), which every test target reuses.
