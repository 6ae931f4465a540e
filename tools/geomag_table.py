"""``python tools/geomag_table.py``: print autopilot/core/geomag.py's declination table from the World Magnetic
Model (needs ``pip install pygeomag``, a development tool only: the flight stack reads the printed table)."""

from __future__ import annotations


def main() -> None:
    from pygeomag import GeoMag

    gm = GeoMag()
    for lat in range(-80, 81, 10):
        row = [round(gm.calculate(glat=lat, glon=lon, alt=0.0, time=2026.0).d * 10) for lon in range(-180, 181, 10)]
        print("    (" + ", ".join(str(v) for v in row) + "),")


if __name__ == "__main__":
    main()
