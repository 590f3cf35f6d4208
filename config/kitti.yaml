# KITTI (odometry / SemanticKITTI) rig: Velodyne HDL-64E and the left colour camera (image_2), rectified.
# Calibration of KITTI object frame 000008: T_cam_lidar is Tr_velo_to_cam (to the reference camera 0),
# R is R0_rect and P is P2, so that pixel ~ P2 . R0_rect . Tr_velo_to_cam . [x y z 1]^T (paper Eq. 1).
# The model is the authors' SemanticKITTI PMF-ResNet34 (the HDL-64E statistics below are its normalisation),
# imported (not shipped; see README, "The authors' released models"); the shipped synthetic model is for
# config/synthetic.yaml's simulated sensor and warns here:
#   epmf import --authors-checkpoint best_IOU_model.pth --profile semantickitti-pmf --out models/pmf_semantickitti.onnx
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
        image_topic: /kitti/camera_color_left/image_raw
        info_topic: /kitti/camera_color_left/camera_info
        rectified: true
        T_cam_lidar: [0.007533744909, -0.9999713898, -0.0006166020175, -0.00406976603, 0.01480249036, 0.0007280732971, -0.9998902082, -0.07631617785, 0.9998620749, 0.007523790002, 0.01480755024, -0.2717806101, 0.0, 0.0, 0.0, 1.0]
        intrinsics:
          width: 1242
          height: 375
          K: [721.5377, 0.0, 609.5593, 0.0, 721.5377, 172.854, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [0.9999238849, 0.009837759659, -0.007445048075, -0.009869795293, 0.9999421239, -0.004278459121, 0.007402527146, 0.004351614043, 0.9999631047]
          P: [721.5377, 0.0, 609.5593, 44.85728, 0.0, 721.5377, 172.854, 0.2163791, 0.0, 0.0, 1.0, 0.002745884]
    crop:
      stride: 32
      size: [0, 0]
      extend_above: 0
    model:
      path: ../models/pmf_semantickitti.onnx
      providers: [CPUExecutionProvider]
      threads: 0
    sync:
      queue_size: 10
      slop: 0.05
      camera_timeout: 0.5
