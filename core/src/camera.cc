#include "handlift/core/camera.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace handlift {

absl::Status CameraIntrinsics::Validate() const {
  for (const auto& [name, f] : {std::pair{"fx", fx}, std::pair{"fy", fy}}) {
    if (!(f >= kMinFocalLength && f <= kMaxPixelCoordinate)) {
      return absl::InvalidArgumentError(absl::StrCat("camera ", name, " must be in [",
                                                     kMinFocalLength, ", ", kMaxPixelCoordinate,
                                                     "] pixels, got ", f));
    }
  }
  for (const auto& [name, c] : {std::pair{"cx", cx}, std::pair{"cy", cy}}) {
    if (!(std::abs(c) <= kMaxPixelCoordinate)) {
      return absl::InvalidArgumentError(absl::StrCat("camera ", name,
                                                     " must be finite and within +-",
                                                     kMaxPixelCoordinate, " pixels, got ", c));
    }
  }
  if (width < 0) return absl::InvalidArgumentError(absl::StrCat("camera width must be >= 0, got ", width));
  if (height < 0) return absl::InvalidArgumentError(absl::StrCat("camera height must be >= 0, got ", height));
  return absl::OkStatus();
}

}  // namespace handlift
