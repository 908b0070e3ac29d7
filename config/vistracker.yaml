# vistracker_ros configuration: one place for every stage's settings.
# ROS nodes read their section as `node_name: ros__parameters:`; the CLI reads the same file.
# Every node also takes reliable_input and input_depth (ingest: false, the sensor-data QoS, 10;
# the others, which read stage outputs: true, 300), output_depth (300), diagnostics_period (1.0 s),
# loss_grace (2.0 s), silent_after (5.0 s) and threads (1); `vistracker run` sets the first two for a replay.
body:
  model: anny            # anny | smpl; every node that poses a body gets it as body_model
  model_path: ""         # SMPL only: your SMPL_NEUTRAL.pkl (cannot ship with the package); body_model_path
evaluation:
  window_seconds: 10.0   # the paper's w=10 sliding-window Procrustes
  samples: 10000         # area samples per mesh for the Chamfer distance
# --- the runtime graph: one section per node (`vistracker node NAME` and `vistracker run`) ---
detector:                        # in front of ingest for video: and camera: sources (images alone)
  ros__parameters:
    image: camera/image_raw      # its outputs default to this topic's siblings
    person_mask: ""              # each of these four: empty for the image's sibling topic
    keypoints: ""
    object_mask: ""
    object_roi: ""               # sensor_msgs/RegionOfInterest: (re)starts the object's mask tracking
    object_masks: track          # track (from object_box / object_roi) | upstream (another node's masks)
    object_segmenter: learned    # learned (the trained segmenter) | grabcut: how the tracked mask is refined
    object_box: [0]              # x y w h (px) of the object in the first frame ([0]: none yet)
    object: ""                   # category or mesh: a lost object's mask re-seeded from the tracked pose
    mask_threshold: 0.5          # MediaPipe's segmentation probability for a person pixel
    min_detection_confidence: 0.5
    min_tracking_confidence: 0.7
    seed: 0                      # GrabCut's k-means: the masks repeat exactly
    facing_check: true           # swap MediaPipe's sides where the facing check sees the person turned away
    max_queue: 4                 # frames waiting for the detector (a live camera's oldest go first)
    reliable_input: false
ingest:
  ros__parameters:
    image: camera/image_raw      # masks, keypoints and camera_info default to its siblings
    camera_info: ""              # each of these four: empty for the image's sibling topic
    person_mask: ""
    object_mask: ""
    keypoints: ""
    slop: 0.01                   # seconds
    sync_queue: 10
    intrinsics: [0.0]            # fx fy cx cy without camera_info ([0]: fov_deg, else Kinect k1 scaled)
    fov_deg: 0.0                 # horizontal field of view without camera_info (0: the Kinect k1's, 96°)
    camera_info_wait: 1.0        # seconds a frame waits for its camera_info
    min_person_pixels: 16
    reliable_input: false        # false: the sensor-data QoS profile
prefit:
  ros__parameters:
    window: 64
    stride: 16
    iterations: 60
    max_update_seconds: 0.45     # a live camera's bound on an update: the fit stops early (0: its evaluations alone bound it)
    floor: true                  # the floor term (feet on one plane in the camera frame); false for a moving camera
    level_camera: true           # the floor's plane has no roll (a tripod, a robot's head); false for a camera tilted sideways
    camera_height: 0.0           # the camera's height above the floor, m, where known (a robot's TF): fixes the body's scale (0: unknown)
    camera_pitch: .nan           # the optical axis' angle below the horizon, degrees, where known (a robot's TF): the floor's normal (.nan: fitted)
    silhouette: 0.0              # the person-mask term's weight (0: off); video: and camera: sources set 1
    smooth: true                 # SmoothNet over each frame as it leaves the window (no added latency)
    lifter: ""                   # the lifter's weights (empty: the packaged one); video: and camera: sources set the MediaPipe-trained one
    flush_after: 1.0
    max_queue: 256
    drop_policy: drop_oldest     # or drop_newest
sifnet:
  ros__parameters:
    weights: ""                  # empty: the packaged weights
    object: ""                   # category or mesh file (its symmetry); `run` sets it from a sequence
    points: 2000                 # surface search: starting points,
    keep: 300                    #   of them moved onto the object,
    steps: 3                     #   moves
    camera_pitch: .nan           # degrees below the horizon, where known: the floor under the bodies, for weights trained with --floor (.nan: fitted)
    max_waiting: 160             # frames waiting for their SMPL-T body (the prefit's lag)
    max_queue: 64
    drop_policy: drop_oldest
markers:
  ros__parameters:
    object: ""                   # category or mesh file; `run` sets it from a sequence
    contact_distance: 0.02       # m: body vertices this near the object surface are contacts
    object_wait: 120             # bodies waiting for their object pose (it comes after SIF-Net and HVOP-Net)
hvop:
  ros__parameters:
    lag: 30
    every: 10
    window: 180
    occluded_below: 0.5
    weights: ""                  # empty: the packaged weights
    smooth_input: true           # SmoothNet over the input rotations first (the paper's choice)
    object: ""                   # category or mesh file (its symmetry); `run` sets it from a sequence or --object
    slop: 0.0                    # seconds by which the three inputs' stamps may differ
    sync_queue: 300
    flush_after: 1.0
joint:
  ros__parameters:
    object: ""                   # category or mesh file; `run` sets it from a sequence or --object
    window: 24                   # the object stage's sliding windows: frames,
    stride: 8                    #   new frames per update,
    iterations: 40               #   L-BFGS evaluations per update
    max_update_seconds: 0.5      # a live camera's bound on an update (0: its evaluations alone bound it)
    camera_pitch: .nan           # degrees below the horizon, where known: the floor under the bodies, which a free object rests on (.nan: fitted)
    sync_queue: 300
    flush_after: 1.0
    max_queue: 256
    drop_policy: drop_oldest
