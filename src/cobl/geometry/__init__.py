"""Static geometry behind one signed-distance interface (:mod:`cobl.geometry.base`): walls
(:class:`Segments`), furniture and pillars (:class:`Polygons`), maps (:class:`OccupancyGrid`,
the ROS map_server format), and all of them together (:class:`StaticGeometry`)."""

from cobl.geometry.base import SignedDistance
from cobl.geometry.occupancy import MapFormatError, OccupancyGrid
from cobl.geometry.polygons import Polygons
from cobl.geometry.segments import Segments
from cobl.geometry.static import StaticGeometry

__all__ = ["MapFormatError", "OccupancyGrid", "Polygons", "Segments", "SignedDistance", "StaticGeometry"]
