"""Stage 7's order: standing objects first; the classifier's few best, the object deepest in
the hand first."""

from __future__ import annotations

import numpy as np

from stair_grasp.grasp_planner.ranking import ranked

SCORES = np.array([0.2, 0.9, 0.8, 0.7, 0.6, 0.5])
DEPTHS = np.array([0.01, 0.06, 0.03, 0.0, 0.02, 0.005])


def test_the_best_scored_come_shallowest_first_then_the_rest_by_score() -> None:
    # the three best (1, 2, 3) by depth, 3 (nothing between the fingers) last; then 4, 5, 0
    assert ranked(SCORES, DEPTHS, top_k=6, deep_first=3).tolist() == [2, 1, 3, 4, 5, 0]


def test_top_k_cuts_after_the_reorder() -> None:
    assert ranked(SCORES, DEPTHS, top_k=1, deep_first=5).tolist() == [5]
    assert ranked(SCORES, DEPTHS, top_k=2, deep_first=2).tolist() == [2, 1]


def test_deep_first_zero_or_one_ranks_by_score_alone() -> None:
    by_score = [1, 2, 3, 4, 5, 0]
    assert ranked(SCORES, DEPTHS, top_k=6, deep_first=0).tolist() == by_score
    assert ranked(SCORES, DEPTHS, top_k=6, deep_first=1).tolist() == by_score


def test_all_empty_keeps_the_score_order_and_no_candidates_give_none() -> None:
    assert ranked(SCORES, np.zeros(6), top_k=3, deep_first=6).tolist() == [1, 2, 3]
    assert ranked(np.zeros(0), np.zeros(0), top_k=3, deep_first=5).tolist() == []


def test_a_pinch_goes_before_the_held_grasps_it_outscores_from_there_on() -> None:
    pinches = np.array([False, True, False, False, False, False])  # 1 (0.9) is a pinch
    order = ranked(SCORES, DEPTHS, top_k=6, deep_first=3, pinches=pinches)
    # held: the three best 2, 3, 4 by depth (3, with nothing between its fingers, last), then
    # 5, 0; the pinch outscores them all
    assert order.tolist() == [1, 4, 2, 3, 5, 0]
    pinches = np.array([False, False, False, False, False, True])  # 5 (0.5) is a pinch
    order = ranked(SCORES, DEPTHS, top_k=6, deep_first=3, pinches=pinches)
    # held: 1, 2, 3 by depth -> 2, 1, 3; then 4 (0.6), 0 (0.2): the pinch goes in before 0
    assert order.tolist() == [2, 1, 3, 4, 5, 0]


def test_pinches_alone_rank_by_score() -> None:
    order = ranked(SCORES, DEPTHS, top_k=3, deep_first=3, pinches=np.ones(6, bool))
    assert order.tolist() == [1, 2, 3]


def test_held_grasps_of_standing_objects_come_before_all_others() -> None:
    # 3 and 5 hold a standing object; 1 (0.9) is a pinch, the rest hold a flat one
    standing = np.array([False, False, False, True, False, True])
    pinches = np.array([False, True, False, False, False, False])
    order = ranked(SCORES, DEPTHS, top_k=6, deep_first=3, pinches=pinches, standing=standing)
    # standing: 5 (depth 0.005) before 3 (nothing between the fingers); then the flat object's
    # held grasps 2, 4, 0 by depth (0, 4, 2), after the pinch, which outscores them
    assert order.tolist() == [5, 3, 1, 0, 4, 2]


def test_a_pinch_is_never_marked_standing_and_none_standing_changes_nothing() -> None:
    pinches = np.array([False, True, False, False, False, False])
    alone = ranked(SCORES, DEPTHS, top_k=6, deep_first=3, pinches=pinches)
    none = ranked(SCORES, DEPTHS, 6, 3, pinches=pinches, standing=np.zeros(6, bool))
    pinch_marked = ranked(SCORES, DEPTHS, 6, 3, pinches=pinches, standing=pinches)
    assert none.tolist() == alone.tolist() == pinch_marked.tolist()
