"""The Python API in a script: the triangle with and without packet loss, side by side.

    python docs/api_example.py [--duration S]

Nothing is written to disk (``out=None``); ``mypy --strict`` passes on this file
(tests/test_api.py checks it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import swarmrt

TRIANGLE = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"


def compare(duration: float, loss: float) -> dict[str, float]:
    """E_final without and with ``loss`` on every link, and the drop fraction measured."""
    scenario = swarmrt.load(TRIANGLE, duration=duration, follower={"controller": "kanayama"})
    clean = swarmrt.simulate(scenario)
    lossy = swarmrt.simulate(scenario, faults=[f"loss links=* rate={loss}"])
    drop = lossy.summary["faults"]["total"]["drop_fraction"]
    # the DataFrame: final distance of R1 from its formation point, from the time series
    last = lossy.timeseries.iloc[-1]
    r1 = scenario.topology.robot("R1")
    dx = last["R1.x"] - last["ref.x"] - r1.offset[0]
    dy = last["R1.y"] - last["ref.y"] - r1.offset[1]
    return {"E_final": float(clean.summary["E_final"]),
            "E_final_lossy": float(lossy.summary["E_final"]),
            "drop_fraction": float(drop),
            "R1_final_error_lossy": float((dx * dx + dy * dy) ** 0.5)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--loss", type=float, default=0.3, help="loss rate on every link")
    args = parser.parse_args()
    for key, value in compare(args.duration, args.loss).items():
        print(f"{key:>22} {value:.4f}")


if __name__ == "__main__":
    main()
