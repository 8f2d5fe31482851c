"""The vehicle models that ship with quadsim, one folder per vehicle (MJCF ``scene.xml`` with
its vehicle file and a README giving sources). Installed as ``quadsim.assets``; code finds them
with :func:`quadsim.vehicle.model.builtin_model`, never by a path relative to the working directory."""
