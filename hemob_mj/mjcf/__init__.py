"""The MuJoCo scene (MJCF) built from a vehicle description: :mod:`hemob_mj.mjcf.model` writes and
compiles the vehicle, driveline and scene XML, :mod:`hemob_mj.mjcf.texture` the terrain's texture
and the μ_px colour scale. Its old name, ``hemob_mj.build``, still imports (docs/api.md)."""
