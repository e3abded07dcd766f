"""Terrains the simulated Aqua hexapod can walk (or swim) on.

Each terrain is a handful of physical properties that the sensor synthesis in
``backend/sim/physics.py`` turns into signals: how hard the ground is (touchdown spikes),
how much it damps (grass), how far the legs sink (sand), and, for the wet terrains, water
depth, waves, buoyancy and drag. The speed and current *levels* per cycle frequency of the
thesis's four terrains are calibrated separately (``backend/sim/params.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

# The thesis's four terrains first (facts.json "terrains"), then the extra ones.
THESIS_TERRAINS: tuple[str, ...] = ("concrete", "grass", "dry_sand", "wet_sand")
TERRAINS: tuple[str, ...] = THESIS_TERRAINS + ("tile", "surf", "water")


@dataclass(frozen=True, slots=True)
class Terrain:
    """Physical properties of one terrain.

    Attributes
    ----------
    name : str
    code : int
        Index into ``TERRAINS`` (used for per-frame terrain columns).
    ground_contact : bool
        Whether the legs touch the ground (False only in deep water).
    hardness : float
        0..1.2, how abruptly the ground stops a leg at touchdown (concrete 1): scales the
        touchdown current spike and the vertical acceleration impulse.
    damping : float
        0..1, viscous resistance of vegetation to the moving leg (grass): damps the body's
        bounce and adds leg current proportional to leg speed.
    sinkage : float
        0..1, how far the legs dig in (dry sand most): stance current ramps up as the leg
        digs, the body sags and the contact lasts longer.
    depth_m : float
        Still-water depth at the robot (0 on land).
    wave_height_m, wave_period_s : float
        Trough-to-crest wave height and period (surf ~1 m, several seconds; facts.json surf).
    buoyancy : float
        0..1, fraction of the body weight the water carries (less stance load, less traction).
    drag : float
        Hydrodynamic drag factor on legs and body (0 on land).
    """

    name: str
    code: int
    ground_contact: bool
    hardness: float
    damping: float
    sinkage: float
    depth_m: float = 0.0
    wave_height_m: float = 0.0
    wave_period_s: float = 0.0
    buoyancy: float = 0.0
    drag: float = 0.0

    @property
    def wet(self) -> bool:
        """Whether the robot is in water here (surf or deep water)."""
        return self.depth_m > 0.0


_TABLE: dict[str, Terrain] = {
    t.name: t
    for t in (
        # Hardness/damping/sinkage are relative physical properties chosen to tell the
        # thesis's story (hard concrete, damping grass, soft dry sand, firmer wet sand).
        Terrain("concrete", 0, True, hardness=1.0, damping=0.05, sinkage=0.0),
        Terrain("grass", 1, True, hardness=0.45, damping=0.8, sinkage=0.15),
        Terrain("dry_sand", 2, True, hardness=0.15, damping=0.25, sinkage=1.0),
        Terrain("wet_sand", 3, True, hardness=0.5, damping=0.15, sinkage=0.45),
        # Tile: hard like concrete but slicker (thesis sec. 4.2.1 leg comparison).
        Terrain("tile", 4, True, hardness=1.1, damping=0.0, sinkage=0.0),
        # Surf: shallow, legs touch a wet-sand bottom, ~1 m breaking waves heave the body.
        Terrain("surf", 5, True, hardness=0.3, damping=0.3, sinkage=0.4, depth_m=0.5,
                wave_height_m=1.0, wave_period_s=7.0, buoyancy=0.55, drag=0.6),
        # Deep water: no ground contact, only swimming makes progress.
        Terrain("water", 6, False, hardness=0.0, damping=0.0, sinkage=0.0, depth_m=3.0,
                wave_height_m=0.4, wave_period_s=7.0, buoyancy=1.0, drag=1.0),
    )
}


def get_terrain(name: str) -> Terrain:
    """The terrain called ``name``.

    Raises
    ------
    ValueError
        If ``name`` is not one of ``TERRAINS`` (the message lists them).
    """
    try:
        return _TABLE[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown terrain {name!r}; valid terrains: {list(TERRAINS)}") from None


def terrain_by_code(code: int) -> Terrain:
    """The terrain with index ``code`` in ``TERRAINS``."""
    return _TABLE[TERRAINS[code]]
