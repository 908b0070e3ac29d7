# vistracker_ros configuration: one place for every stage's settings.
# ROS nodes read their section as `node_name: ros__parameters:`; the CLI reads the same file.
body:
  model: anny            # anny | smpl
  model_path: ""         # SMPL only: your SMPL_NEUTRAL.pkl (cannot ship with the package)
evaluation:
  window_seconds: 10.0   # the paper's w=10 sliding-window Procrustes
  samples: 10000         # area samples per mesh for the Chamfer distance
# --- the runtime graph: one section per node (`vistracker node NAME` and `vistracker run`) ---
ingest:
  ros__parameters:
    image: camera/image_raw      # masks, keypoints and camera_info default to its siblings
    slop: 0.01                   # seconds
    sync_queue: 10
    intrinsics: [0.0]            # fx fy cx cy without camera_info ([0]: Kinect k1 scaled)
    min_person_pixels: 16
    reliable_input: false        # false: the sensor-data QoS profile
prefit:
  ros__parameters:
    window: 64
    stride: 16
    iterations: 60
    max_update_seconds: 0.45     # a live camera's bound on an update: the fit stops early (0: its evaluations alone bound it)
    floor: true                  # the floor term (feet on one plane in the camera frame); false for a moving camera
    flush_after: 1.0
    max_queue: 256
    drop_policy: drop_oldest     # or drop_newest
markers:
  ros__parameters:
    object: ""                   # category or mesh file; `run` sets it from a sequence
    contact_distance: 0.02       # m: body vertices this near the object surface are contacts
hvop:
  ros__parameters:
    lag: 30
    every: 10
    window: 180
    occluded_below: 0.5
