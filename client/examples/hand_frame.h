/* One frame of 2D keypoints of a right hand (pixels, MediaPipe order) seen by
 * a 640x480 camera with fx = fy = 600: frame 0 of tests/client/data. A real
 * app gets these from its hand detector every camera frame. */
#ifndef HANDLIFT_CLIENT_EXAMPLES_HAND_FRAME_H_
#define HANDLIFT_CLIENT_EXAMPLES_HAND_FRAME_H_

static const double kExampleKeypoints[21][2] = {
    {292.0884, 333.9389}, {259.1525, 309.4375}, {220.9444, 264.5486}, {221.4908, 226.7140},
    {245.9031, 209.9064}, {219.2465, 225.2764}, {172.8495, 169.2734}, {150.3984, 150.1325},
    {136.9511, 143.6101}, {248.1292, 227.1448}, {224.4651, 160.7055}, {208.0061, 134.6036},
    {196.8111, 123.2959}, {274.6710, 235.3169}, {263.7892, 175.8096}, {254.2786, 150.6283},
    {246.6711, 143.2212}, {304.6164, 246.6577}, {286.7068, 249.2677}, {277.4553, 279.8211},
    {282.5041, 292.6488}};

#endif /* HANDLIFT_CLIENT_EXAMPLES_HAND_FRAME_H_ */
