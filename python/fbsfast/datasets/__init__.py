"""Generated datasets with exact answers: :func:`road_noise`."""

from .roadnoise import SIZES, Geometry, RoadNoise, geometry, road_noise

__all__ = ["road_noise", "RoadNoise", "SIZES", "geometry", "Geometry"]
