"""Camera models and rigid/similarity alignment."""
from vistracker_ros.geometry.camera import KINECT_K1, CameraIntrinsics, project, silhouette
from vistracker_ros.geometry.procrustes import Similarity, umeyama

__all__ = ["KINECT_K1", "CameraIntrinsics", "Similarity", "project", "silhouette", "umeyama"]
