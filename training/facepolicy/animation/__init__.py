"""Face animation from phone timings: phones -> visemes -> ARKit weights -> vertices."""
from .animate import animate, frame_visemes, n_frames_for
from .style import SpeakerStyle
from .upper_face import UpperFaceModel
from .visemes import VISEMES, phone_viseme, viseme_segments

__all__ = ["animate", "frame_visemes", "n_frames_for", "SpeakerStyle", "UpperFaceModel", "VISEMES",
           "phone_viseme", "viseme_segments"]
