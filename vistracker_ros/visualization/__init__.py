"""Drawing tracked meshes over input images."""
from vistracker_ros.visualization.overlay import MeshLayer, draw_meshes

__all__ = ["MeshLayer", "draw_meshes"]
