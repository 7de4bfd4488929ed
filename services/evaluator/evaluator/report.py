"""Reports of a run: JSON (everything), Markdown (the paper's layout, ours beside the paper's),
and a PNG of every trajectory over the world's map."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from PIL import Image, ImageDraw

from evaluator.cases import XY, CaseFile
from evaluator.core import CaseResult, Summary, ideal_goal, paper_summary, summarise
from sim_robot.core.world import BoxPart, CylinderPart, SpherePart, World


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _xy(point: XY | None) -> str:
    return "–" if point is None else f"({point.x:.2f}, {point.y:.2f})"


def _cell(text: str | None) -> str:
    return "–" if not text else text.replace("|", "\\|").replace("\n", " ")


def markdown(cases: CaseFile, results: Sequence[CaseResult], method: str) -> str:
    """Return the run as a Markdown table in the paper's layout, the paper's figures beside."""
    ours = summarise(results)
    paper = paper_summary(cases)
    by_id = {c.id: c for c in cases.cases}
    navigating = any(r.navigate for r in results)
    reached = "R (m)" if navigating else "estimated goal (m)"
    lines = [
        f"### {cases.name} — grounding `{method}`",
        "",
        f"| prompt | reply | target | I (m) | {reached} | error (m) | paper error (m) "
        "| goal vs ideal (m) | time (s) | paper time (s) | distance (m) | paper distance (m) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        row = by_id[r.id].paper
        point = (
            XY(x=r.final_pose.x, y=r.final_pose.y) if r.navigate and r.final_pose else r.estimate
        )
        target = r.expected_target if r.target_named else f"✗ {r.detected or 'none'}"
        reply = r.reply if r.outcome.value == "succeeded" else f"{r.outcome.value}: {r.failure}"
        lines.append(
            f"| {_cell(r.prompt)} | {_cell(reply)} | {target} | "
            f"({r.start.x:.2f}, {r.start.y:.2f}) | {_xy(point)} | {_num(r.error_m, 3)} | "
            f"{_num(row.error_m if row else None, 3)} | {_num(r.goal_error_m, 3)} | "
            f"{_num(r.time_s, 1)} | {_num(row.time_s if row else None, 1)} | "
            f"{_num(r.distance_m if r.navigate else None)} | "
            f"{_num(row.distance_m if row else None)} |"
        )
    lines += ["", _means(ours, paper), ""]
    return "\n".join(lines)


def _means(ours: Summary, paper: Summary | None) -> str:
    p = paper
    return (
        f"Succeeded {ours.succeeded}/{ours.cases} ({ours.success_rate:.0%}). Means over the "
        f"successes — error {_num(ours.mean_error_m, 3)} m (paper "
        f"{_num(p.mean_error_m if p else None, 3)}), goal vs ideal "
        f"{_num(ours.mean_goal_error_m, 3)} m, time {_num(ours.mean_time_s, 1)} s (paper "
        f"{_num(p.mean_time_s if p else None, 1)}), distance {_num(ours.mean_distance_m)} m "
        f"(paper {_num(p.mean_distance_m if p else None)})."
    )


def report_json(cases: CaseFile, results: Sequence[CaseResult], method: str) -> str:
    """Return the whole run as JSON."""
    paper = paper_summary(cases)
    return json.dumps(
        {
            "name": cases.name,
            "robot": cases.robot,
            "method": method,
            "summary": summarise(results).model_dump(mode="json"),
            "paper_summary": paper.model_dump(mode="json") if paper else None,
            "cases": [r.model_dump(mode="json") for r in results],
        },
        indent=2,
    )


# ---------------------------------------------------------------- the plot

_TRACK_COLOURS = [(220, 50, 47), (38, 139, 210), (133, 153, 0), (211, 54, 130), (42, 161, 152)]


def _footprints(world: World) -> list[tuple[list[tuple[float, float]], tuple[int, int, int]]]:
    """Return floor polygons of walls and object parts, with their colours."""
    shapes: list[tuple[list[tuple[float, float]], tuple[int, int, int]]] = []
    for wall in world.walls:
        (x0, y0), (x1, y1) = wall.start, wall.end
        nx, ny = -(y1 - y0) / wall.length, (x1 - x0) / wall.length
        h = wall.thickness / 2
        shapes.append(
            (
                [
                    (x0 + nx * h, y0 + ny * h),
                    (x1 + nx * h, y1 + ny * h),
                    (x1 - nx * h, y1 - ny * h),
                    (x0 - nx * h, y0 - ny * h),
                ],
                wall.colour,
            )
        )
    for obj in world.objects:
        c, s = math.cos(obj.pose.yaw), math.sin(obj.pose.yaw)
        for part in obj.parts:
            px, py = obj.pose.x + c * part.x - s * part.y, obj.pose.y + s * part.x + c * part.y
            if isinstance(part, BoxPart):
                yaw = obj.pose.yaw + part.yaw
                hx, hy = part.size[0] / 2, part.size[1] / 2
                cy, sy = math.cos(yaw), math.sin(yaw)
                corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                poly = [(px + cy * a - sy * b, py + sy * a + cy * b) for a, b in corners]
            else:
                assert isinstance(part, CylinderPart | SpherePart)
                poly = [
                    (
                        px + part.radius * math.cos(k * math.pi / 8),
                        py + part.radius * math.sin(k * math.pi / 8),
                    )
                    for k in range(16)
                ]
            shapes.append((poly, obj.part_colour(part)))
    return shapes


def plot(world: World, cases: CaseFile, results: Sequence[CaseResult], path: Path) -> None:
    """Draw every case's trajectory, goal and ground truth over the world's floor plan."""
    shapes = _footprints(world)
    points = [p for poly, _ in shapes for p in poly]
    for r in results:
        points += [(q.x, q.y) for q in r.trajectory]
        if r.estimate:
            points.append((r.estimate.x, r.estimate.y))
    for case in cases.cases:
        points.append((case.ground_truth.x, case.ground_truth.y))
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    margin = 0.5
    x0, x1, y0, y1 = min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin
    scale = min(900 / (x1 - x0), 900 / (y1 - y0))
    size = (int((x1 - x0) * scale) + 1, int((y1 - y0) * scale) + 1)

    def px(x: float, y: float) -> tuple[float, float]:
        return ((x - x0) * scale, (y1 - y) * scale)  # map +y up

    image = Image.new("RGB", size, (250, 250, 248))
    draw = ImageDraw.Draw(image)
    grid = math.floor(x0)
    while grid <= x1:  # one line a metre
        draw.line([px(grid, y0), px(grid, y1)], fill=(232, 232, 228))
        grid += 1
    grid = math.floor(y0)
    while grid <= y1:
        draw.line([px(x0, grid), px(x1, grid)], fill=(232, 232, 228))
        grid += 1
    for poly, colour in shapes:
        draw.polygon([px(*p) for p in poly], fill=colour, outline=(60, 60, 60))
    by_id = {c.id: c for c in cases.cases}
    for i, r in enumerate(results):
        colour = _TRACK_COLOURS[i % len(_TRACK_COLOURS)]
        track = [px(q.x, q.y) for q in r.trajectory]
        if len(track) > 1:
            draw.line(track, fill=colour, width=3)
        sx, sy = px(r.start.x, r.start.y)
        draw.ellipse([sx - 5, sy - 5, sx + 5, sy + 5], outline=colour, width=2)
        draw.text((sx + 7, sy - 7), r.id, fill=colour)
        if r.estimate:
            ex, ey = px(r.estimate.x, r.estimate.y)
            draw.line([ex - 6, ey - 6, ex + 6, ey + 6], fill=colour, width=2)
            draw.line([ex - 6, ey + 6, ex + 6, ey - 6], fill=colour, width=2)
        ideal = ideal_goal(by_id[r.id])
        ix, iy = px(ideal.x, ideal.y)
        draw.rectangle([ix - 3, iy - 3, ix + 3, iy + 3], outline=(90, 90, 90))
    for case in cases.cases:
        gx, gy = px(case.ground_truth.x, case.ground_truth.y)
        draw.ellipse([gx - 4, gy - 4, gx + 4, gy + 4], fill=(0, 0, 0))
    draw.text(
        (8, 8),
        # ASCII only: Pillow's built-in font has no other glyphs.
        "o start   - trajectory   x estimated goal   [] ideal goal   (.) ground truth   grid 1 m",
        fill=(40, 40, 40),
    )
    image.save(path)
