"""hemob: a MuJoCo simulator of a hybrid-electric 4x4 with a controllable power
transmitting unit (HE-PTU), its mobility indices and controllers."""
__version__ = "0.1.0"
