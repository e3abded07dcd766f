"""GET gaits, terrains and courses: what the console offers in its menus."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from backend.sim.courses import COURSES, get_course
from backend.sim.terrains import TERRAINS, get_terrain
from pipeline.config import DEFAULT_GAIT_MAP
from pipeline.gaits import CATALOGUE

router = APIRouter(tags=["catalogue"])


@router.get("/gaits", summary="The gait catalogue")
def list_gaits() -> list[dict[str, Any]]:
    """Every gait an override may name: parameters, mode (walk / swim) and description."""
    return [{**g.to_dict(), "description": g.description} for g in CATALOGUE.values()]


@router.get("/terrains", summary="Terrains and their gaits")
def list_terrains() -> list[dict[str, Any]]:
    """The terrains the simulator knows, whether they are wet, and the mapped gait."""

    out = []
    for name in TERRAINS:
        t = get_terrain(name)
        out.append({"name": name, "wet": t.wet, "ground_contact": t.ground_contact,
                    "depth_m": t.depth_m, "wave_height_m": t.wave_height_m,
                    "wave_period_s": t.wave_period_s,
                    # The pipeline's own map (Table 5-1 with tile, surf, water), so the
                    # console shows the gait the pipeline would pick.
                    "gait": DEFAULT_GAIT_MAP.get(name)})
    return out


@router.get("/courses", summary="Built-in simulator courses")
def list_courses() -> list[dict[str, Any]]:
    """Each course's terrain patches in order (``length_m`` each) and where it turns."""

    out = []
    for name in COURSES:
        c = get_course(name)
        out.append({"name": name, "length_m": c.length_m, "turn_at_m": c.turn_at_m,
                    "patches": [{"terrain": t, "length_m": ln} for t, ln in c.patches]})
    return out
