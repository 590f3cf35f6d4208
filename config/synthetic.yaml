# Synthetic rig (epmf sim's default): a 64-beam HDL-64E-like LiDAR 1.73 m above the road and one front
# colour camera with KITTI's intrinsics (1242 x 375), rectified, 0.27 m ahead of and 0.08 m below the LiDAR.
# The camera is named image_2, as on KITTI, so dataset folders hold image_2/ and calib.txt's P2.
# pixel ~ P . R . T_cam_lidar . [x y z 1]^T (paper Eq. 1), with R = I and P = [K | 0].
# Simulate with: epmf sim dataset --rig config/synthetic.yaml --lidar hdl64e --frames N --seed S --out DIR
segmenter:
  ros__parameters:
    lidar:
      topic: /sim/lidar/points
      frame_id: lidar
      feature_frame: lidar
      normalization:  # (d, x, y, z, r) of the returns in the camera's view, measured on simulator data:
        # epmf sim stats --rig config/synthetic.yaml --lidar hdl64e --frames 100 --seed 0
        mean: [17.09, 15.86, 0.66, -1.09, 0.19]
        std: [12.06, 11.76, 6.75, 0.82, 0.15]
    projection:
      min_depth: 0.1
    cameras: [image_2]
    camera:
      image_2:
        image_topic: /sim/camera/front/image_raw
        info_topic: /sim/camera/front/camera_info
        rectified: true
        T_cam_lidar: [0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, -0.08, 1.0, 0.0, 0.0, -0.27, 0.0, 0.0, 0.0, 1.0]
        intrinsics:
          width: 1242
          height: 375
          K: [721.5377, 0.0, 609.5593, 0.0, 721.5377, 172.854, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [721.5377, 0.0, 609.5593, 0.0, 0.0, 721.5377, 172.854, 0.0, 0.0, 0.0, 1.0, 0.0]
    crop:
      stride: 32
      size: [0, 0]
      extend_above: 0
    model:
      path: ../models/epmf_synthetic.onnx
      providers: [CPUExecutionProvider]
      threads: 0
    sync:
      queue_size: 10
      slop: 0.05
      camera_timeout: 0.5
      lidar_timeout: 1.0
    output:
      topic: ~/labels
      overlay: false
      max_pending: 1
    diagnostics:
      period: 1.0
