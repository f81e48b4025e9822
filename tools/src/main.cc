// handlift: the command-line front end of the Fast Lifting library.
#include <cstdio>
#include <string>
#include <vector>

#include "commands.h"
#include "common.h"

namespace handlift::tools {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {LiftCommand(), FitCommand(), CalibrateCommand(),
                                                SynthCommand(), EvalCommand(), ProjectCommand()};
  return commands;
}

namespace {

void PrintUsage(FILE* out) {
  std::fputs(
      "usage: handlift <command> [flags]   (handlift <command> --help for its flags)\n\n"
      "commands:\n",
      out);
  for (const Command& c : Commands()) std::fprintf(out, "  %-10s %s\n", c.name, c.summary);
  std::fputs("\nFormats: docs/formats.md. Exit codes: 0 ok, 1 bad input, 2 usage error.\n", out);
}

}  // namespace
}  // namespace handlift::tools

int main(int argc, char** argv) {
  using handlift::tools::Commands;
  if (argc < 2) {
    handlift::tools::PrintUsage(stderr);
    return handlift::tools::kExitUsage;
  }
  const std::string name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    handlift::tools::PrintUsage(stdout);
    return 0;
  }
  for (const auto& c : Commands()) {
    if (name == c.name) return c.run(std::vector<std::string>(argv + 2, argv + argc));
  }
  std::fprintf(stderr, "handlift: unknown command '%s'\n\n", name.c_str());
  handlift::tools::PrintUsage(stderr);
  return handlift::tools::kExitUsage;
}
