"""Arrays that are views of the same memory: told apart by address, and rows of one array
taken as they lie instead of copied."""

import numpy as np


def memory_key(a):
    """What tells arrays that are views of the same memory, in the same shape (the same
    values): its address, strides and shape."""
    return a.__array_interface__["data"][0], a.strides, a.shape


def consecutive(parts):
    """The rows of ``parts`` (C-contiguous arrays of one dtype and row shape) one after another
    as a view of the array they are all views of, where they lie in it so (the reader's
    sensors, the window's samples); None where they do not (they are to be copied)."""
    base = parts[0].base if parts else None
    if not isinstance(base, np.ndarray) or not base.flags.c_contiguous:
        return None
    start = at = parts[0].__array_interface__["data"][0]
    for p in parts:
        same = p.dtype == base.dtype and p.shape[1:] == parts[0].shape[1:]
        if p.base is not base or not p.flags.c_contiguous or not same:
            return None
        if p.size and p.__array_interface__["data"][0] != at:  # (an empty one's lies anywhere)
            return None
        at += p.nbytes
    first = (start - base.__array_interface__["data"][0]) // base.itemsize
    flat = base.reshape(-1)[first : first + (at - start) // base.itemsize]
    return flat.reshape(-1, *parts[0].shape[1:])
