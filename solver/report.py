"""The run report: the series behind "error against run time", totals, skipped work."""
from __future__ import annotations

import time
from dataclasses import asdict


class RunReport:
    def __init__(self, settings):
        self.settings = asdict(settings)
        self.start = time.perf_counter()
        self.last = self.start
        self.stages: dict[str, float] = {}
        self.iterations: list[dict] = []
        self.skipped: list[dict] = []
        self.warnings: list[str] = []
        self.importance = False
        self.stop_reason = "error threshold reached"
        self.totals: dict = {}
        # input triangles cut along the outlines of geometry touching them (solver/contact.py)
        self.contact_cuts = {"triangles": 0, "pieces": 0, "coincident": 0}
        # bake points at concave edges solved with a partner on each face they touch (solver/corners.py)
        self.edge_points = {"points": 0, "partners": 0, "reused": 0}
        # the final gather's points: bake points with distinct position, normal and face, and the
        # points they are gathered as (a vertex's corners in a flat face are one, solver/bake.py)
        self.gather_points = {"bake_points": 0, "merged_points": 0}
        self.link_budget = {"max_links": 0, "max_elements": 0, "first_links": 0, "first_links_capped": False}
        self.estimate = None  # the final estimate at the bake points (solver.estimate)

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def total_seconds(self) -> float:
        return self.totals.get("seconds", self.elapsed())

    def add_stage(self, name: str):
        now = time.perf_counter()
        self.stages[name] = self.stages.get(name, 0.0) + now - self.last
        self.last = now

    def skip(self, what: str, why: str):
        self.skipped.append({"what": what, "why": why})

    def iteration(self, **fields):
        fields["seconds"] = self.elapsed()
        self.iterations.append(fields)

    def finish(self, caster, h, n_links: int):
        last = self.iterations[-1] if self.iterations else {}
        seconds = self.elapsed()
        self.totals = {
            "seconds": seconds,
            "elements": int(len(h)),
            "leaves": int(last.get("leaves", 0)),
            "links": int(n_links),
            "rays": int(caster.rays_cast),
            "ray_seconds": float(caster.seconds),
            "rays_per_second": float(caster.rays_cast / caster.seconds) if caster.seconds > 0 else 0.0,
            "embree_share": float(caster.seconds / seconds) if seconds > 0 else 0.0,
            "estimated_error": float(self.estimate["estimated_error"] if self.estimate
                                     else last.get("estimated_error", 0.0)),
        }

    def as_dict(self) -> dict:
        last = self.iterations[-1] if self.iterations else {}
        rb, ep = last.get("response_rb", 0.0), last.get("response_epsi", 0.0)
        return {
            "settings": self.settings,
            "importance": self.importance,
            "stop_reason": self.stop_reason,
            "stages": self.stages,
            "iterations": self.iterations,
            "totals": self.totals,
            "detector_response": {"R_B": rb, "E_Psi": ep,
                                  "relative_difference": abs(rb - ep) / max(abs(rb), 1e-300)},
            "contact_cuts": self.contact_cuts,
            "edge_points": self.edge_points,
            "gather_points": self.gather_points,
            "link_budget": self.link_budget,
            "estimate": self.estimate,
            "skipped": self.skipped,
            "warnings": self.warnings,
        }
