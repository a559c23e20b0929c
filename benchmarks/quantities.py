"""The benchmarks' plain-text output: one line a quantity, nested dicts as ``key.sub``."""

from __future__ import annotations


def print_quantities(out: dict, width: int = 40, header: bool = False) -> None:
    """Print ``out`` as ``name value`` lines, names padded to ``width`` (numbers to 4
    significant digits, lists of numbers to 3, strings as they are)."""
    if header:
        print(f"{'quantity':{width}s} value")
    for key, value in out.items():
        if isinstance(value, dict):
            for k, v in value.items():
                print(f"{key + '.' + k:{width}s} {v:.4g}")
        elif isinstance(value, list):
            print(f"{key:{width}s} " + " ".join(f"{v:.3g}" for v in value))
        elif isinstance(value, str):
            print(f"{key:{width}s} {value}")
        else:
            print(f"{key:{width}s} {value:.4g}")
