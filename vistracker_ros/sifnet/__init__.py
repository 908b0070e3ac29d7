"""SIF-Net (paper Sec. 3.3): the object's pose, visibility and contacts per frame, conditioned on SMPL-T."""
from vistracker_ros.sifnet.inputs import SifNetInputError
from vistracker_ros.sifnet.model import SIFNET_PATH, SIFNet, load_sifnet
from vistracker_ros.sifnet.predict import PreparedFrame, SifNetOutput, SifNetPredictor, surface_search

__all__ = ["SIFNET_PATH", "PreparedFrame", "SIFNet", "SifNetInputError", "SifNetOutput", "SifNetPredictor",
           "load_sifnet", "surface_search"]
