# nuScenes rig: Velodyne HDL-32E (LIDAR_TOP) and six undistorted 1600 x 900 cameras.
# Calibration of sample n015-2018-07-24-11-22-45+0800 at 1532402927.647951 s: T_cam_lidar takes
# LIDAR_TOP points into each camera frame; the images are undistorted, so P = [K | 0] and R = I.
# The model is the authors' nuScenes EPMF-ResNet34, imported (not shipped; see README, "The authors'
# released models"):
#   epmf import --authors-checkpoint best_IOU_model.pth --profile nuscenes-epmf --out models/epmf_nuscenes.onnx
# Its metadata carries the 17 classes (nuScenes-lidarseg's 16 + ignore) and the input contract, which names
# these cameras: every camera but CAM_BACK resized to 450 x 960, points kept by horizontal sector, canvases
# padded to multiples of 64. Cameras are listed in the authors' order (it decides exact confidence ties).
# Intensity is fed as nuScenes stores it (0..255). The authors' ego-motion compensation between sweep and
# exposure needs the vehicle's pose: set ego_motion.topic (and T_ego_lidar) to use it; the rig.yaml that
# `epmf convert nuscenes` writes into a bag does. Off here: one static T_cam_lidar per camera.
segmenter:
  ros__parameters:
    lidar:
      topic: /LIDAR_TOP
      frame_id: LIDAR_TOP
      # Six views around the car: x, y, z in each camera's frame make every view look alike to the net.
      feature_frame: camera
      normalization:  # nuScenes statistics of (d, x, y, z, r) in camera frame, as the EPMF authors stored them
        mean: [12.87, 0.01, 0.44, 11.97, 19.07]
        std: [13.21, 6.05, 1.96, 12.50, 21.23]
    projection:
      min_depth: 0.1
    cameras: [CAM_FRONT, CAM_FRONT_RIGHT, CAM_BACK_RIGHT, CAM_BACK, CAM_BACK_LEFT, CAM_FRONT_LEFT]
    camera:
      CAM_FRONT:
        image_topic: /CAM_FRONT/image_rect_compressed
        info_topic: /CAM_FRONT/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [0.9999702573, 0.003407371463, 0.006920742337, 0.01687305048, 0.006852706429, 0.01958963275, -0.9997846484, -0.3290238976, -0.003542212304, 0.9998022914, 0.01956570148, -0.4292221665, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0355 s
        intrinsics:
          width: 1600
          height: 900
          K: [1266.417203, 0.0, 816.2670197, 0.0, 1266.417203, 491.5070658, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [1266.417203, 0.0, 816.2670197, 0.0, 0.0, 1266.417203, 491.5070658, 0.0, 0.0, 0.0, 1.0, 0.0]
      CAM_FRONT_RIGHT:
        image_topic: /CAM_FRONT_RIGHT/image_rect_compressed
        info_topic: /CAM_FRONT_RIGHT/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [0.5515798926, -0.8336985707, -0.02657583728, 0.01736752503, -0.01031499077, 0.02504088171, -0.999633193, -0.3381285965, 0.8340582848, 0.5516517162, 0.00521245366, -0.6078003049, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0276 s
        intrinsics:
          width: 1600
          height: 900
          K: [1260.847445, 0.0, 807.9682445, 0.0, 1260.847445, 495.3344269, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [1260.847445, 0.0, 807.9682445, 0.0, 0.0, 1260.847445, 495.3344269, 0.0, 0.0, 0.0, 1.0, 0.0]
      CAM_FRONT_LEFT:
        image_topic: /CAM_FRONT_LEFT/image_rect_compressed
        info_topic: /CAM_FRONT_LEFT/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [0.5729948878, 0.8192594051, 0.02215468138, 0.1367270201, 0.002771717962, 0.02509514987, -0.9996812344, -0.3350239396, -0.8195542693, 0.572873652, 0.01210863702, -0.510656774, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0431 s
        intrinsics:
          width: 1600
          height: 900
          K: [1272.597947, 0.0, 826.6154927, 0.0, 1272.597947, 479.7516539, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [1272.597947, 0.0, 826.6154927, 0.0, 0.0, 1272.597947, 479.7516539, 0.0, 0.0, 0.0, 1.0, 0.0]
      CAM_BACK:
        image_topic: /CAM_BACK/image_rect_compressed
        info_topic: /CAM_BACK/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [-0.9999396801, 0.004745348822, -0.009902726859, -0.002994914772, 0.009939325973, 0.007752242964, -0.999920547, -0.2787434757, -0.004668203648, -0.999958694, -0.00779894134, -1.007525444, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0104 s
        intrinsics:
          width: 1600
          height: 900
          K: [809.2209906, 0.0, 829.2196003, 0.0, 809.2209906, 481.7784238, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [809.2209906, 0.0, 829.2196003, 0.0, 0.0, 809.2209906, 481.7784238, 0.0, 0.0, 0.0, 1.0, 0.0]
      CAM_BACK_LEFT:
        image_topic: /CAM_BACK_LEFT/image_rect_compressed
        info_topic: /CAM_BACK_LEFT/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [-0.3170582354, 0.9480797648, 0.0248759836, -0.2361766398, 0.01989865303, 0.03287343681, -0.9992614388, -0.2432390749, -0.9481973052, -0.316329062, -0.02928830497, -0.435816288, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0005 s
        intrinsics:
          width: 1600
          height: 900
          K: [1256.741481, 0.0, 792.1125741, 0.0, 1256.741481, 492.7757465, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [1256.741481, 0.0, 792.1125741, 0.0, 0.0, 1256.741481, 492.7757465, 0.0, 0.0, 0.0, 1.0, 0.0]
      CAM_BACK_RIGHT:
        image_topic: /CAM_BACK_RIGHT/image_rect_compressed
        info_topic: /CAM_BACK_RIGHT/camera_info
        compressed: true
        rectified: true
        T_cam_lidar: [-0.3569853604, -0.9334108829, -0.03613242507, 0.0596768707, -0.005249686539, 0.04068526626, -0.9991582036, -0.2718262672, 0.9340952039, -0.3564951718, -0.01942415908, -0.4928893149, 0.0, 0.0, 0.0, 1.0]
        # camera stamp minus LiDAR stamp in this sample: -0.0201 s
        intrinsics:
          width: 1600
          height: 900
          K: [1259.513741, 0.0, 807.2529054, 0.0, 1259.513741, 501.1957988, 0.0, 0.0, 1.0]
          D: [0.0, 0.0, 0.0, 0.0, 0.0]
          distortion_model: plumb_bob
          R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
          P: [1259.513741, 0.0, 807.2529054, 0.0, 0.0, 1259.513741, 501.1957988, 0.0, 0.0, 0.0, 1.0, 0.0]
    crop:  # for models with the default contract (CAC); the imported model's contract sets its own canvas
      stride: 32
      size: [0, 0]
      extend_above: 0
    model:
      path: ../models/epmf_nuscenes.onnx
      providers: [CPUExecutionProvider]
      threads: 0
    sync:
      queue_size: 12
      # The six cameras fire as the LiDAR sweeps past them: up to ~50 ms apart from the sweep stamp.
      slop: 0.06
      camera_timeout: 0.5
