#!/usr/bin/env python3
"""Independent check of the error (docs/method.md §6) with numpy and the reference .uni
reader of the Blender/mantaflow scene generator used to bake data/ (not part of this repository): prints the error in percent for the given A B folders."""
import sys, os
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "shared", "datagen"))
import numpy as np
from uni_reader import stack_sequence

def error(a, b):
    h = np.where(np.sign(a) == np.sign(b), 0.0, np.minimum(1.0, np.abs(a.astype(np.float64) - b)))
    return 100.0 * h.sum() / a.size

for a, b in zip(sys.argv[1::2], sys.argv[2::2]):
    A, _ = stack_sequence(a); B, _ = stack_sequence(b)
    print(f"{a} {b}: {error(A, B):.6f}")
