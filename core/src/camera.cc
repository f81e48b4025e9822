#include "handlift/core/camera.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace handlift {

absl::Status CameraIntrinsics::Validate() const {
  if (!std::isfinite(fx) || fx <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("camera fx must be finite and > 0, got ", fx));
  }
  if (!std::isfinite(fy) || fy <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("camera fy must be finite and > 0, got ", fy));
  }
  if (!std::isfinite(cx)) return absl::InvalidArgumentError("camera cx must be finite");
  if (!std::isfinite(cy)) return absl::InvalidArgumentError("camera cy must be finite");
  if (width < 0) return absl::InvalidArgumentError(absl::StrCat("camera width must be >= 0, got ", width));
  if (height < 0) return absl::InvalidArgumentError(absl::StrCat("camera height must be >= 0, got ", height));
  return absl::OkStatus();
}

}  // namespace handlift
