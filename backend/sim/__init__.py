"""The simulated Aqua hexapod: terrains, courses, legs, sensor synthesis and calibration."""

from backend.sim.courses import COURSES, Course, get_course
from backend.sim.simulate import SimRun, Simulator, TruthBlock, simulate
from backend.sim.terrains import TERRAINS, THESIS_TERRAINS, Terrain, get_terrain

__all__ = [
    "COURSES", "Course", "get_course", "SimRun", "Simulator", "TruthBlock", "simulate",
    "TERRAINS", "THESIS_TERRAINS", "Terrain", "get_terrain",
]
