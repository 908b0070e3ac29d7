"""Camera models and rigid/similarity alignment."""
from vistracker_ros.geometry.camera import KINECT_K1, CameraIntrinsics, fill_triangles, project, silhouette
from vistracker_ros.geometry.procrustes import Similarity, umeyama

__all__ = ["KINECT_K1", "CameraIntrinsics", "Similarity", "fill_triangles", "project", "silhouette", "umeyama"]
