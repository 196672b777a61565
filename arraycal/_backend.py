"""Pick numpy or casadi for the elementwise maths of the forward model.

The forward model is written once, component by component, with only arithmetic and the functions
below, so that the same source evaluates numpy arrays (simulate, Fisher information) and traces
casadi symbols (the solver's NLP).
"""

import casadi as ca
import numpy as np

_SYMBOLIC = (ca.SX, ca.MX)


def xp(*values):
    """Return the module (``casadi`` or ``numpy``) that handles ``values`` elementwise."""
    return ca if any(isinstance(v, _SYMBOLIC) for v in values) else np
