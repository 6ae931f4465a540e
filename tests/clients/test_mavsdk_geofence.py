"""MAVSDK (v4, the native binding) plans a geofence and rally points on the SIL vehicle over UDP loopback, as PX4's
``test/mavsdk_tests/test_fence_upload.py`` does: the geofence plugin's upload / download / clear, then the raw
fence items of PX4's test (malformed polygons refused INVALID_ARGUMENT, the active plan unchanged; a vertex count
rounded; a waypoint UNSUPPORTED), and rally points through mission_raw. Every await has a wall-clock timeout."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import pytest
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync, MissionRawError, MissionRawResult
from pymavlink.dialects.v20 import common as M

from tests.clients.test_mavsdk import ORIGIN, Flight

FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
STORED_ITEMS = 64  # PX4's fence capacity, and ours


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("mavsdk_fence"))
    f.geofence = GeofenceAsync(f.system)
    f.mission_raw = MissionRawAsync(f.system)
    yield f
    f.close()


def point(north: float, east: float) -> Point:
    lat, lon, _ = ORIGIN.to_global(north, east, 0.0)
    return Point(lat, lon)


def test_the_geofence_plugin_uploads_downloads_and_clears(flight):
    square = Polygon([point(-30, -30), point(30, -30), point(30, 30), point(-30, 30)], FenceType.INCLUSION)
    zone = Circle(point(10, 5), 4.0, FenceType.EXCLUSION)
    flight.run(flight.geofence.upload_geofence(GeofenceData([square], [zone])), 15.0)
    got = flight.run(flight.geofence.download_geofence(), 15.0)
    assert len(got.polygons) == 1 and len(got.circles) == 1
    (polygon,), (circle,) = got.polygons, got.circles
    assert polygon.fence_type == FenceType.INCLUSION and circle.fence_type == FenceType.EXCLUSION
    for a, b in zip(polygon.points, square.points, strict=True):
        assert (a.latitude_deg, a.longitude_deg) == pytest.approx((b.latitude_deg, b.longitude_deg), abs=1e-7)
    assert circle.radius == pytest.approx(4.0)
    flight.run(flight.geofence.clear_geofence(), 15.0)
    empty = flight.run(flight.geofence.download_geofence(), 15.0)
    assert empty.polygons == [] and empty.circles == []


@dataclass(frozen=True)
class FenceItem:
    command: int
    param1: float
    latitude: int
    longitude: int


def _item(command: int, param1: float, north_m: float, east_m: float) -> FenceItem:
    lat, lon, _ = ORIGIN.to_global(north_m, east_m, 0.0)
    return FenceItem(command, param1, round(lat * 1e7), round(lon * 1e7))


def _raw(items: list[FenceItem], mission_type: int = FENCE) -> list[MissionItem]:
    return [MissionItem(seq, M.MAV_FRAME_GLOBAL_INT, i.command, 1 if seq == 0 else 0, 0, i.param1, 0.0, 0.0, 0.0,
                        i.latitude, i.longitude, 0.0, mission_type) for seq, i in enumerate(items)]


def test_pxfours_fence_upload_checks(flight):
    """PX4's test_fence_upload_rejects_malformed_polygons, against this vehicle."""

    def upload(items):
        try:
            flight.run(flight.mission_raw.upload_geofence(_raw(items)), 15.0)
        except MissionRawError as e:
            return e.result
        return MissionRawResult.SUCCESS

    def stored():
        return [FenceItem(i.command, i.param1, i.x, i.y) for i in flight.run(flight.mission_raw.download_geofence(),
                                                                              15.0)]

    triangle = [_item(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 3.0, 3000.0 * math.cos(a), 3000.0 * math.sin(a))
                for a in (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)]

    def reject(label, items, result=MissionRawResult.INVALID_ARGUMENT):
        assert upload(items) == result, label
        assert stored() == triangle, label + ": the active plan changed"

    assert upload(triangle) == MissionRawResult.SUCCESS
    assert stored() == triangle
    circle = _item(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 50.0, 500.0, -500.0)
    for changed in (replace(triangle[1], command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION),
                    replace(triangle[1], param1=4.0), circle):
        reject(f"vertex replaced by {changed}", [triangle[0], changed, triangle[2]])
        assert upload(triangle) == MissionRawResult.SUCCESS
    for count in (4.0, math.nan, math.inf, -math.inf, -1.0, 2.0, STORED_ITEMS + 0.5, 65536.0):
        reject(f"vertex count {count}", [replace(v, param1=count) for v in triangle])
    for count in (2.5, 3.4):
        assert upload([replace(v, param1=count) for v in triangle]) == MissionRawResult.SUCCESS
        assert stored() == triangle, f"vertex count {count}"
    reject("not a fence item", [replace(triangle[0], command=M.MAV_CMD_NAV_WAYPOINT, param1=0.0)],
           MissionRawResult.UNSUPPORTED)


def test_rally_points_upload_and_download(flight):
    points = [_item(M.MAV_CMD_NAV_RALLY_POINT, 0.0, 20.0, 0.0), _item(M.MAV_CMD_NAV_RALLY_POINT, 0.0, -5.0, 15.0)]
    flight.run(flight.mission_raw.upload_rally_points(_raw(points, RALLY)), 15.0)
    got = flight.run(flight.mission_raw.download_rallypoints(), 15.0)
    assert [(i.command, i.x, i.y, i.mission_type) for i in got] == [(p.command, p.latitude, p.longitude, RALLY)
                                                                      for p in points]
