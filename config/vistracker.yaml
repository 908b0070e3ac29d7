# vistracker_ros configuration: one place for every stage's settings.
# ROS nodes read their section as `node_name: ros__parameters:`; the CLI reads the same file.
body:
  model: anny            # anny | smpl
  model_path: ""         # SMPL only: your SMPL_NEUTRAL.pkl (cannot ship with the package)
evaluation:
  window_seconds: 10.0   # the paper's w=10 sliding-window Procrustes
  samples: 10000         # area samples per mesh for the Chamfer distance
