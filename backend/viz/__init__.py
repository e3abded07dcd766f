"""Renderers attached to the runtime as sinks.

The viser 3D view (``viser_scene``), the rerun streams (``rerun_stream``, served by
``rerun_server``, laid out by ``blueprint``) and the hexapod's shapes (``hexapod_geometry``).
Import the modules themselves: nothing is re-exported here, so importing one does not load
both viser and rerun.
"""
