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

The live viewer gets fewer entities (``rerun_stream._LIVE_GROUPS``): ``/power/electric``
(power, energy per metre), ``/power/battery`` (V, A), ``/robot/motion`` (speed, heave) and
``/classifier/posterior`` (a scalar per terrain) carry a batch of series each; the views
list both layouts, so one blueprint serves the viewer and the .rrd.
"""

from __future__ import annotations

import rerun.blueprint as rrb

TIMELINE = "time"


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
                           contents=["/power/power_w", "/power/energy_per_metre_jpm",
                                     "/power/electric"]),
        rrb.TimeSeriesView(origin="/power", name="Battery (V, A)",
                           contents=["/power/voltage_v", "/power/current_a",
                                     "/power/battery"]),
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
