# The handlift CLI: its pieces (flags, evaluation metrics) and the binary end to end.
handlift_add_test(tools_flags_test SOURCES flags_test.cc LIBS handlift_tools_lib)
handlift_add_test(tools_eval_test SOURCES eval_test.cc LIBS handlift_tools_lib)
handlift_add_test(tools_cli_test SOURCES cli_test.cc LIBS handlift_io handlift_core)
target_compile_definitions(tools_cli_test PRIVATE HANDLIFT_CLI="$<TARGET_FILE:handlift>")
add_dependencies(tools_cli_test handlift)
