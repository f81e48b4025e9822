// The client's plain types <-> handlift.v1 messages, in one place.
#ifndef HANDLIFT_CLIENT_SRC_CONVERT_H_
#define HANDLIFT_CLIENT_SRC_CONVERT_H_

#include <grpcpp/support/status.h>

#include "handlift/client/client.h"
#include "handlift/v1/handlift.pb.h"

namespace handlift::client::internal {

namespace v1 = ::handlift::v1;

// Everything but seq (the session assigns it).
void FrameToProto(const Frame& frame, v1::FrameIn* out);

// Everything but rtt (the session measures it).
void PoseFromProto(const v1::PoseOut& in, Pose* out);

// The OpenSession request for `options`; INVALID_ARGUMENT if profile_pb is
// not a serialized handlift.v1.Profile.
grpc::Status OpenRequestFromOptions(const SessionOptions& options, v1::OpenSessionRequest* out);

SessionInfo InfoFromProto(const v1::OpenSessionResponse& in);

}  // namespace handlift::client::internal

#endif  // HANDLIFT_CLIENT_SRC_CONVERT_H_
