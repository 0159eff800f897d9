"""The engine plugin's C structs the tests hand its laws through ctypes (hemob_mj/plugin/src/hemob.h),
declared once: the library is one shared object, and a function's ``argtypes`` name one
Structure class, so every test file that calls a law declares it with these."""
from __future__ import annotations

import ctypes

D = ctypes.c_double


class Wheel(ctypes.Structure):
    _fields_ = [(n, D) for n in ("s", "tan_a", "f_x", "f_y", "r_x")]


class Brake(ctypes.Structure):
    _fields_ = [(n, D) for n in ("integral", "field", "target", "t_cmd", "frictionloss", "torque")]
