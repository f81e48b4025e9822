// The subcommands of the handlift binary (one file each).
#ifndef HANDLIFT_TOOLS_SRC_COMMANDS_H_
#define HANDLIFT_TOOLS_SRC_COMMANDS_H_

#include "common.h"

namespace handlift::tools {

const Command& LiftCommand();
const Command& FitCommand();
const Command& CalibrateCommand();
const Command& SynthCommand();
const Command& EvalCommand();
const Command& ProjectCommand();

}  // namespace handlift::tools

#endif  // HANDLIFT_TOOLS_SRC_COMMANDS_H_
