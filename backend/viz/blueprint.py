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

The live viewer gets a layout of its own (``build_live_blueprint``) over one entity per view
(``rerun_stream._LIVE_VIEWS``), each row a batch of series::

    /live/terrain      Scalars   estimate, truth (class index)
    /live/classifier   Scalars   confidence, then p(terrain | packet) per known terrain
    /live/motion       Scalars   speed m/s, heave m, gait fc Hz
    /live/power        Scalars   power W, energy per metre J/m, battery V, battery A
    /gait/*, /operator/*  TextLog  gait changes and switches, operator commands and events

It has no feature space (a spatial view) and shows the last ``LIVE_WINDOW_S`` of each plot,
so a frame costs the same after an hour as after a minute: in software rendering (headless
Chromium, SwiftShader) the viewer's frames are what limit how fast it takes data in.
"""

from __future__ import annotations

import rerun.blueprint as rrb

TIMELINE = "time"
LIVE_WINDOW_S = 60.0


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


def build_live_blueprint() -> rrb.Blueprint:
    """The live viewer's layout: four plots of the last minute and one log, panels
    collapsed (see the module docstring)."""
    window = [rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative())]
    left = rrb.Vertical(
        rrb.Horizontal(
            rrb.TimeSeriesView(origin="/live/terrain", name="Terrain: estimate vs truth",
                               time_ranges=window),
            rrb.TextDocumentView(origin="/terrain/classes", name="Terrain classes"),
            column_shares=[3, 1],
        ),
        rrb.TimeSeriesView(origin="/live/classifier", name="Confidence and posteriors",
                           time_ranges=window),
    )
    right = rrb.Vertical(
        rrb.TimeSeriesView(origin="/live/motion", name="Speed, heave (truth), gait fc",
                           time_ranges=window),
        rrb.TimeSeriesView(origin="/live/power", name="Power, energy per metre, battery",
                           time_ranges=window),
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
