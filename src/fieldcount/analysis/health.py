"""The verdict on a finished run, from its ``summary.json`` figures: ``ok``, or ``needs_look``
with one sentence per problem and its likely fix (shown in the report, on stderr, and, with
``--strict``, as exit status 3). Pure: plain numbers in, a dict out; used by the analytics,
which see the planting grid, so ``fieldcount report`` refreshes it too."""

from __future__ import annotations

__all__ = [
    "HEALTH_OK",
    "HEALTH_LOOK",
    "FULL_POSE_SHARE",
    "MAX_MISSING_SHARE",
    "MIN_HEIGHT_SHARE",
    "assess_health",
]

HEALTH_OK = "ok"
HEALTH_LOOK = "needs_look"  # the run finished, but its result needs a look (exit 3 with --strict)
# below this share of frames with a pose a run goes on with a warning (a cut log)
FULL_POSE_SHARE = 0.99
# more missing planting places than this share of the grid: the count is implausible
MAX_MISSING_SHARE = 0.5
# with the ground-level filter on, fewer trees than this share with a crown height from their
# parallax: the filter judged too few, and green on the ground may be among the rest. The
# development flight grass_dark 501 before its fix counted 264 trees for 142, 26 with a height
# (10 %), and a real photo flown at 100 m with `classical` 13,722 for 773, 1,136 with one
# (8 %); the thirty-second session's right runs had 71-100 % (grass_dark 501 after the fix:
# 108 of 153), and an earlier session's learned run of that photo flight 469 of 846 (55 %,
# detection.md)
MIN_HEIGHT_SHARE = 0.25
# ... judged on at least this many trees (a handful says nothing)
MIN_TREES_FOR_HEIGHT_SHARE = 20


def assess_health(
    trees: int,
    frames_processed: int | None,
    detections: int,
    pose_share: float | None = None,
    pose_cause: str = "",
    missing_trees: int | None = None,
    height_filter_stood_aside: bool = False,
    trees_with_height: int | None = None,
) -> dict[str, object]:
    """The verdict: ``pose_share`` of the frames had a pose (None: not checked), for the
    likely cause ``pose_cause``; ``missing_trees`` on the planting grid (None: no grid);
    ``frames_processed`` None for a result not made from one video (a merged field);
    ``height_filter_stood_aside``: the ground-level filter was on, but no crowns of the
    flight were seen to stand, so it kept every candidate; ``trees_with_height``: how many of
    the trees have a crown height from their parallax, where the filter was on (None: off or
    not known)."""
    problems: list[str] = []
    if pose_share is not None and pose_share < FULL_POSE_SHARE:
        cause = f" ({pose_cause})" if pose_cause else ""
        problems.append(
            f"only {pose_share:.0%} of the frames had a pose{cause}: trees outside the log's "
            "time range are not counted"
        )
    if frames_processed is None:
        pass
    elif frames_processed == 0:
        problems.append("no frame was processed: check --frames and the video")
    elif trees == 0:
        what = (
            "the detector found nothing"
            if detections == 0
            else f"{detections} detections, none became a tree"
        )
        problems.append(
            f"no tree in {frames_processed} frames ({what}): try another detector or a preset "
            "for the field (bare_soil, cover_crop, palms, forest), see docs/detection.md"
        )
    if height_filter_stood_aside and trees:
        problems.append(
            "no crowns were seen to stand above the ground (their parallax reads ground level), "
            "so ground-level green was not told from trees and every candidate counted: check "
            "the video's sync with the log (--video-start) and the camera file"
        )
    if (
        trees_with_height is not None
        and not height_filter_stood_aside
        and trees >= MIN_TREES_FOR_HEIGHT_SHARE
        and trees_with_height < MIN_HEIGHT_SHARE * trees
    ):
        problems.append(
            f"only {trees_with_height} of the {trees} trees have a crown height from their "
            "parallax, so the ground-level filter could not judge the rest and green on the "
            "ground may be counted among them: try --detector learned (see docs/detection.md), "
            "and check the video's sync with the log (--video-start)"
        )
    if missing_trees and trees and missing_trees > MAX_MISSING_SHARE * (trees + missing_trees):
        problems.append(
            f"{missing_trees} missing trees beside {trees} found: far fewer trees than the "
            "planting grid implies; the detector may miss most crowns (see docs/detection.md)"
        )
    return {"verdict": HEALTH_LOOK if problems else HEALTH_OK, "problems": problems}
