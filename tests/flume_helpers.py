"""The shortened flume the flume tests run (tests/test_flume_runs.py,
tests/test_flume_scene.py, tests/test_fused.py)."""


def short_flume(walls: str) -> dict:
    """A 6 m flume, 0.8 m wide, with a 3.2 m cover (four channel widths, so
    that rough walls can take most of the load): about 120 floes, 3 logs."""
    return {"name": f"short_{walls}", "seed": 3,
            "channel": {"length": 6.0, "width": 0.8, "boom_x": 5.0, "barrier_upstream": 1.0,
                        "cover_upstream": 4.2, "walls": walls, "depth": 0.173},
            "water": {"cd1": 0.03, "vw1": 0.14, "cd2": 0.05, "vw2": 0.15},
            "ice": {"max_floes": 400},
            "boom": {"segments": 3, "sag": 0.24},
            "feed": {"start": "prefill"},
            "run": {"phase1_max": 15.0, "phase2_max": 45.0, "rest_speed": 0.003, "rest_hold": 2.0,
                    "average": 2.0, "settle": 0.5},
            "numerics": {"skin": 0.008},
            "output": {"snapshot_interval": 5.0, "probes": 300}}
