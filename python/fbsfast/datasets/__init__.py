"""Generated datasets with exact answers: :func:`road_noise`."""

from .roadnoise import SIZES, RoadNoise, road_noise

__all__ = ["road_noise", "RoadNoise", "SIZES"]
