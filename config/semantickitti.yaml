# SemanticKITTI rig (KITTI odometry sequences 04-12; 08 is the validation sequence): Velodyne HDL-64E and the
# left colour camera (image_2), 1226 x 370, rectified. SemanticKITTI's calib.txt convention: pixel ~ P2 . Tr .
# [x y z 1]^T, where Tr (velo_to_cam) already lands in the rectified camera-0 frame, so there is no separate
# R0_rect: R = I here (the object-benchmark convention of config/kitti.yaml has one). Sequences 00-02 and 03
# have other calibrations: copy P2 and Tr of their calib.txt into T_cam_lidar and intrinsics.P below.
# The model is the authors' SemanticKITTI PMF-ResNet34, imported (not shipped; see README, "The authors'
# released models"):
#   epmf import --authors-checkpoint best_IOU_model.pth --profile semantickitti-pmf --out models/pmf_semantickitti.onnx
# Its metadata carries the classes (SemanticKITTI's 19 + unlabeled), normalisation and input contract (the
# authors' keep rule and the whole image padded to a multiple of 16: 370 x 1226 -> 384 x 1232).
segmenter:
  ros__parameters:
    lidar:
      topic: /kitti/velo/pointcloud
      frame_id: velo_link
      feature_frame: lidar
      normalization:  # SemanticKITTI statistics of (d, x, y, z, r), as the EPMF authors computed them
        mean: [12.12, 10.88, 0.23, -1.04, 0.21]
        std: [12.32, 11.47, 6.91, 0.86, 0.16]
    projection:
      min_depth: 0.1
    cameras: [image_2]
    camera:
      image_2:
        image_topic: /kitti/image_2/image_raw
        info_topic: /kitti/image_2/camera_info
        rectified: true
        # Tr of calib.txt (sequences 04-12), completed with [0, 0, 0, 1]
        T_cam_lidar: [-0.001857739385241, -0.9999659513510, -0.008039975204516, -0.004784029760483, -0.006481465826011, 0.008051860151134, -0.9999466081774, -0.07337429464231, 0.9999773098287, -0.001805528627661, -0.006496203536139, -0.3339968064433, 0.0, 0.0, 0.0, 1.0]
        intrinsics:
          width: 1226
          height: 370
          K: [707.0912, 0.0, 601.8873, 0.0, 707.0912, 183.1104, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          # P2 of calib.txt (sequences 04-12)
          P: [707.0912, 0.0, 601.8873, 46.88783, 0.0, 707.0912, 183.1104, 0.1178601, 0.0, 0.0, 1.0, 0.006203223]
    model:
      path: ../models/pmf_semantickitti.onnx
      providers: [CPUExecutionProvider]
      threads: 0
    sync:
      queue_size: 10
      slop: 0.05
      camera_timeout: 0.5
