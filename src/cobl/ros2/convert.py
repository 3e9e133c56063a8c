"""Between ROS 2 messages and what the planner sees: robot state from odometry, people by name
into stable rows, an occupancy grid into static geometry, and controls, plans and predictions
back into ``cmd_vel``, ``nav_msgs/Path`` and RViz markers.

Frames (the tf-free convention of :mod:`cobl.ros2.node`): odometry, people, goal and map are in
one fixed frame (``odom`` by default); ``cmd_vel`` is in the robot's base frame (REP 103: x
forward, y left, z up). Positions are m, velocities m/s, angles rad.
"""

from __future__ import annotations

import math

import numpy as np

from cobl.ros2 import messages as m


def yaw_of(q: m.Quaternion) -> float:
    """rad, the rotation about z of a (unit) quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def quaternion_of(yaw: float) -> m.Quaternion:
    """The quaternion of a rotation by ``yaw`` rad about z."""
    return m.Quaternion(0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def robot_from_odometry(odom: m.Odometry, dynamics: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(position [2] m, velocity [2] m/s, state [n])`` in the odometry's frame: its twist is in
    the child (base) frame and is turned by the yaw; ``state`` as :mod:`cobl.dynamics` holds it
    (a unicycle's heading, a double integrator's velocity)."""
    p = odom.pose.pose.position
    yaw = yaw_of(odom.pose.pose.orientation)
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = odom.twist.twist.linear.x, odom.twist.twist.linear.y
    position = np.array([p.x, p.y], dtype=np.float64)
    velocity = np.array([c * vx - s * vy, s * vx + c * vy], dtype=np.float64)
    if dynamics == "unicycle":
        state = np.array([p.x, p.y, yaw])
    elif dynamics == "double-integrator":
        state = np.concatenate([position, velocity])
    else:
        state = position.copy()
    return position, velocity, state


def turn_rate_from_odometry(odom: m.Odometry, dynamics: str) -> float | None:
    """rad/s, a unicycle's turn rate: the odometry's yaw rate (``twist.angular.z``, the same in
    the base and the fixed frame); ``None`` for other robots or where it is not finite."""
    rate = float(odom.twist.twist.angular.z)
    return rate if dynamics == "unicycle" and math.isfinite(rate) else None


class PeopleRows:
    """People by name in fixed rows, so that row p is the same person from message to message
    (what the predictors difference); a row is given to a new name when its person has been
    missing for ``forget_after_s`` s. ``capacity`` rows in all."""

    def __init__(self, capacity: int = 64, forget_after_s: float = 2.0) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity, self.forget_after_s = int(capacity), float(forget_after_s)
        self.rows: dict[str, int] = {}
        self.last_seen = np.full(self.capacity, -np.inf)
        self.dropped = 0  # people refused for want of a row

    def update(self, people: m.People, now: float) -> tuple[np.ndarray, np.ndarray]:
        """``(positions [capacity, 2] m, velocities [capacity, 2] m/s)`` of the people in
        ``people`` at time ``now`` s, NaN rows for everyone else."""
        positions = np.full((self.capacity, 2), np.nan)
        velocities = np.full((self.capacity, 2), np.nan)
        for index, person in enumerate(people.people):
            name = person.name or f"#{index}"
            row = self.rows.get(name)
            if row is None:
                row = self._free_row(now)
                if row is None:
                    self.dropped += 1
                    continue
                self.rows[name] = row
            self.last_seen[row] = now
            positions[row] = (person.position.x, person.position.y)
            velocities[row] = (person.velocity.x, person.velocity.y)
        return positions, velocities

    def _free_row(self, now: float) -> int | None:
        used = set(self.rows.values())
        for row in range(self.capacity):
            if row not in used:
                return row
        stale = int(np.argmin(self.last_seen))
        if now - self.last_seen[stale] < self.forget_after_s:
            return None
        self.rows = {name: row for name, row in self.rows.items() if row != stale}
        return stale


def static_from_grid(grid: m.OccupancyGrid, occupied_threshold: int = 65, unknown_occupied: bool = True):
    """The :class:`~cobl.geometry.StaticGeometry` of a ``nav_msgs/OccupancyGrid``: cells at or
    above ``occupied_threshold`` % are occupied, unknown cells (−1) too where
    ``unknown_occupied`` (map_server's trinary maps mark the outside of a building unknown).
    Row 0 is the lowest y, as in the message. A rotated map origin is refused."""
    from cobl.errors import ConfigError
    from cobl.geometry import StaticGeometry
    from cobl.geometry.occupancy import OccupancyGrid

    info = grid.info
    if info.width == 0 or info.height == 0:
        return None
    if len(grid.data) != info.width * info.height:
        raise ConfigError(f"map: {len(grid.data)} cells for a {info.width} × {info.height} grid")
    if abs(yaw_of(info.origin.orientation)) > 1e-6:
        raise ConfigError("map: a rotated origin is not supported (publish the map axis-aligned with its frame)")
    cells = np.asarray(grid.data, dtype=np.int16).reshape(info.height, info.width)
    occupied = (cells >= occupied_threshold) | ((cells < 0) & unknown_occupied)
    origin = np.array([info.origin.position.x, info.origin.position.y])
    return StaticGeometry.build(maps=[OccupancyGrid(occupied, float(info.resolution), origin, source="ros2:/map")])


MAP_RESOLUTION = 0.05  # m per cell of a map drawn from walls and polygons (map_server's usual 5 cm)


MAP_MARGIN = 2.0  # m of free cells a drawn map keeps around everything it covers (outside a map is occupied)


def grid_from_static(static, frame: str, stamp: m.Time, resolution: float = MAP_RESOLUTION,
                     cover: np.ndarray | None = None) -> m.OccupancyGrid:
    """A ``nav_msgs/OccupancyGrid`` (0 free, 100 occupied) of :class:`~cobl.geometry.StaticGeometry`:
    a single occupancy map as it is; walls and polygons drawn onto ``resolution`` m cells over
    their bounds and the points ``cover [K, 2]`` m (where the robot and the people went),
    :data:`MAP_MARGIN` beyond, a cell occupied where the geometry comes within half its diagonal
    of its centre (so a wall crossing it marks it, and a thin wall leaves no gap). Beyond a
    map's edge is occupied, so an open end of a corridor ends where the drawn map does."""
    from cobl.geometry.occupancy import OccupancyGrid

    maps = [p for p in static.parts if isinstance(p, OccupancyGrid)]
    if len(maps) == 1 and len(static.parts) == 1:
        occupied, resolution, origin = maps[0].occupied, float(maps[0].resolution), np.asarray(maps[0].origin, float)
    else:
        low, high = np.asarray(static.bounds, dtype=np.float64)
        if cover is not None:
            cover = np.asarray(cover, dtype=np.float64).reshape(-1, 2)
            cover = cover[np.all(np.isfinite(cover), axis=1)]
            if len(cover):
                low, high = np.minimum(low, cover.min(axis=0)), np.maximum(high, cover.max(axis=0))
        low, high = low - MAP_MARGIN, high + MAP_MARGIN
        origin = low
        width, height = (np.ceil((np.asarray(high) - origin) / resolution).astype(int) + 1)
        x = origin[0] + (np.arange(width) + 0.5) * resolution
        y = origin[1] + (np.arange(height) + 0.5) * resolution
        centres = np.stack(np.meshgrid(x, y), axis=-1)  # [H, W, 2], row 0 the lowest y
        occupied = static.distance_np(centres) < resolution * np.sqrt(0.5)
    info = m.MapMetaData(stamp, float(resolution), int(occupied.shape[1]), int(occupied.shape[0]),
                         m.Pose(m.Point(float(origin[0]), float(origin[1]), 0.0)))
    return m.OccupancyGrid(m.Header(stamp, frame), info, (np.asarray(occupied, dtype=np.int8) * 100).reshape(-1).tolist())


def twist_from_control(control: np.ndarray, dynamics: str, yaw: float, velocity: np.ndarray, dt: float) -> m.Twist:
    """The ``cmd_vel`` of one control: a single integrator's world velocity turned into the base
    frame (a holonomic base: x and y); a unicycle's (v, ω) as linear.x and angular.z; a double
    integrator's acceleration as the velocity it reaches in ``dt`` s from ``velocity [2]`` m/s,
    in the base frame."""
    u = np.asarray(control, dtype=np.float64)
    if dynamics == "unicycle":
        return m.Twist(m.Vector3(float(u[0]), 0.0, 0.0), m.Vector3(0.0, 0.0, float(u[1])))
    world = np.asarray(velocity, dtype=np.float64) + u * dt if dynamics == "double-integrator" else u
    c, s = math.cos(yaw), math.sin(yaw)
    return m.Twist(m.Vector3(float(c * world[0] + s * world[1]), float(-s * world[0] + c * world[1]), 0.0), m.Vector3())


def path_from_states(states: np.ndarray, frame: str, stamp: m.Time, dt: float) -> m.Path:
    """``states [2, T+1]`` m as a ``nav_msgs/Path`` in ``frame``, pose k stamped ``stamp + k·dt``
    and facing along the path."""
    x = np.asarray(states, dtype=np.float64)
    if x.size == 0 or not np.all(np.isfinite(x)):
        return m.Path(m.Header(stamp, frame), [])
    step = np.diff(x, axis=1, append=x[:, -1:])
    headings = np.arctan2(step[1], step[0])
    t0 = stamp.seconds()
    poses = [m.PoseStamped(m.Header(m.Time.from_seconds(t0 + k * dt), frame),
                           m.Pose(m.Point(float(x[0, k]), float(x[1, k]), 0.0), quaternion_of(float(headings[k]))))
             for k in range(x.shape[1])]
    return m.Path(m.Header(stamp, frame), poses)


def markers_from_predictions(predictions: np.ndarray, barrier_radius: float, frame: str, stamp: m.Time) -> m.MarkerArray:
    """RViz markers of the people the plan was made around: per person a line strip of its
    predicted path (``predictions [Q, 2, T+1]`` m) and a flat disc of the barrier radius at its
    position now; a leading DELETEALL clears the previous replan's markers."""
    markers = [m.Marker(m.Header(stamp, frame), "cobl", 0, action=m.DELETEALL)]
    header = m.Header(stamp, frame)
    for q, path in enumerate(np.asarray(predictions, dtype=np.float64)):
        finite = np.all(np.isfinite(path), axis=0)
        if not finite[0]:
            continue
        points = [m.Point(float(px), float(py), 0.0) for px, py in path[:, finite].T]
        markers.append(m.Marker(header, "cobl/predictions", q, m.LINE_STRIP, m.ADD, m.Pose(), m.Vector3(0.05, 0.0, 0.0),
                                m.ColorRGBA(1.0, 0.5, 0.0, 1.0), points=points))
        markers.append(m.Marker(header, "cobl/barriers", q, m.CYLINDER, m.ADD,
                                m.Pose(m.Point(float(path[0, 0]), float(path[1, 0]), 0.0)),
                                m.Vector3(2 * barrier_radius, 2 * barrier_radius, 0.02), m.ColorRGBA(1.0, 0.0, 0.0, 0.25)))
    return m.MarkerArray(markers)
