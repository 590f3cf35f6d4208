"""Dataset formats, one module each, shared by `epmf convert`, `epmf eval --dataset` and training.

    semantickitti   SemanticKITTI-layout folders (velodyne/, labels/, image_*/, calib.txt, times.txt); the
                    simulator writes this layout too
    nuscenes        nuScenes (v1.0-mini, v1.0-trainval): JSON tables, LIDAR_TOP sweeps, six cameras, lidarseg

No ROS and no torch here: a reader yields Frames and raw label arrays, and a new format is one new file.
"""
