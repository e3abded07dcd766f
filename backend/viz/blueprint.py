"""The rerun blueprint: how the gaitwise streams are laid out in the viewer.

Entity paths written by ``RerunStream`` (``backend/viz/rerun_stream.py``)::

    /features/<gait>            Points2D  PCA features of each packet, class id = label
    /classifier/posterior/<t>   Scalars   p(terrain | packet) per terrain
    /terrain/estimate, /truth   Scalars   terrain class index (legend in /terrain/classes)
    /terrain/confidence         Scalars   confidence of the estimate, 0..1
    /gait/fc_hz                 Scalars   cycle frequency of the gait walked
    /gait/decisions             TextLog   every gait decision with its explanation
    /gait/changes               TextLog   every change of the gait walked
    /robot/speed_mps, heave_m   Scalars   simulator truth
    /power/<quantity>           Scalars   voltage_v, current_a, power_w, energy_per_metre_jpm
    /operator/commands, events  TextLog   the audit trail and operator events

The live viewer gets a layout of its own (``build_live_blueprint``) whose four plots all read
one entity, ``/live``: a component per plot (``LIVE_SERIES``), each row a batch of series, so
a batch to the viewer is one chunk for all of them (each plot's SeriesLines visualizer is
mapped to its component, rerun's "plot any scalar")::

    /live  gaitwise_live:terrain     estimate, truth (class index)
           gaitwise_live:classifier  confidence, then p(terrain | packet) per known terrain
           gaitwise_live:motion      speed m/s, heave m, gait fc Hz
           gaitwise_live:power       power W, energy per metre J/m, battery V, battery A
    /gait/*, /operator/*  TextLog    gait changes and switches, operator commands and events

It has no feature space (a spatial view) and shows the last ``LIVE_WINDOW_S`` of each plot,
so a frame costs the same after an hour as after a minute: in software rendering (headless
Chromium, SwiftShader) the viewer's frames are what limit how fast it takes data in.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from backend.viz.hexapod_geometry import TERRAIN_COLORS, UNKNOWN_COLOR

TIMELINE = "time"
LIVE_WINDOW_S = 60.0
# The live viewer's plots: components of one entity (one chunk a batch for all of them);
# component -> its series (key filled by RerunStream's handlers, label, colour). The
# classifier's component is the confidence, then p(terrain | packet) per known terrain.
LIVE_ENTITY = "/live"
LIVE_ARCHETYPE = "gaitwise_live"
LIVE_SERIES: dict[str, tuple[tuple[str, str, tuple[int, int, int]], ...]] = {
    "terrain": (("estimate", "estimate", (255, 200, 0)), ("truth", "truth", (120, 200, 255))),
    "motion": (("speed", "speed m/s", (120, 200, 255)), ("heave", "heave m", (60, 110, 255)),
               ("fc", "gait fc Hz", (255, 200, 0))),
    "power": (("power", "power W", (230, 80, 80)),
              ("energy", "energy per metre J/m", (140, 220, 120)),
              ("volt", "battery V", (80, 160, 255)), ("amp", "battery A", (255, 160, 60))),
}


def build_blueprint() -> rrb.Blueprint:
    """The default layout: feature space and classifier left, terrain and gait middle,
    power and the logs right; time panel collapsed to one line."""
    history = rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative())
    left = rrb.Vertical(
        rrb.Spatial2DView(origin="/features", name="Feature space (PCA, coloured by class)",
                          time_ranges=[history]),
        rrb.TimeSeriesView(origin="/classifier/posterior", name="Class posteriors"),
        row_shares=[3, 2],
    )
    middle = rrb.Vertical(
        rrb.Horizontal(
            rrb.TimeSeriesView(origin="/terrain", name="Terrain: estimate vs truth",
                               contents=["/terrain/estimate", "/terrain/truth"]),
            rrb.TextDocumentView(origin="/terrain/classes", name="Terrain classes"),
            column_shares=[3, 1],
        ),
        rrb.TimeSeriesView(origin="/terrain/confidence", name="Terrain confidence"),
        rrb.TimeSeriesView(origin="/gait/fc_hz", name="Gait fc (Hz)"),
        rrb.TextLogView(origin="/gait", name="Gait decisions and changes"),
    )
    right = rrb.Vertical(
        rrb.TimeSeriesView(origin="/power", name="Power (W), energy per metre (J/m)",
                           contents=["/power/power_w", "/power/energy_per_metre_jpm"]),
        rrb.TimeSeriesView(origin="/power", name="Battery (V, A)",
                           contents=["/power/voltage_v", "/power/current_a"]),
        rrb.TimeSeriesView(origin="/robot", name="Speed and heave (truth)"),
        rrb.TextLogView(origin="/operator", name="Operator commands and events"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, middle, right, column_shares=[4, 4, 3]),
        rrb.TimePanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )


def _live_plot(component: str, names: list[str], colors: list[tuple[int, int, int]],
               name: str, window: list[rrb.VisibleTimeRange]) -> rrb.TimeSeriesView:
    """A plot of one component of ``LIVE_ENTITY`` (its SeriesLines reads that component)."""
    lines = rr.SeriesLines(names=names, colors=colors).visualizer(mappings=[
        rrb.components.VisualizerComponentMapping(
            target="Scalars:scalars", source_kind=rrb.encodings.ComponentSourceKind.SourceComponent,
            source_component=f"{LIVE_ARCHETYPE}:{component}")])
    return rrb.TimeSeriesView(origin=LIVE_ENTITY, contents=LIVE_ENTITY, name=name,
                              overrides={LIVE_ENTITY: [lines]}, time_ranges=window)


def build_live_blueprint(terrains: list[str]) -> rrb.Blueprint:
    """The live viewer's layout: four plots of the last minute, all from the one entity
    ``LIVE_ENTITY``, and one log; panels collapsed (see the module docstring)."""
    window = [rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative())]

    def plot(component: str, name: str) -> rrb.TimeSeriesView:
        series = LIVE_SERIES[component]
        return _live_plot(component, [label for _, label, _ in series],
                          [color for _, _, color in series], name, window)

    classifier = _live_plot(
        "classifier", ["confidence", *terrains],
        [(90, 90, 90)] + [TERRAIN_COLORS.get(t, UNKNOWN_COLOR) for t in terrains],
        "Confidence and posteriors", window)
    left = rrb.Vertical(
        rrb.Horizontal(
            plot("terrain", "Terrain: estimate vs truth"),
            rrb.TextDocumentView(origin="/terrain/classes", name="Terrain classes"),
            column_shares=[3, 1],
        ),
        classifier,
    )
    right = rrb.Vertical(
        plot("motion", "Speed, heave (truth), gait fc"),
        plot("power", "Power, energy per metre, battery"),
        rrb.TextLogView(origin="/", contents=["/gait/**", "/operator/**"],
                        name="Gait switches, operator commands and events"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[1, 1]),
        rrb.TimePanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )
