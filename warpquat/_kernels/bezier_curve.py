"""The Bezier of SLERPs' device functions, no kernels: a segment's evaluations from its
control points or arc tables, the "time" handle rule's pieces and the window's evaluation
(a segment's handles made where it samples). The kernels that build tables and sample are
in .bezier, the CPU's vectorised window in .gathered: importing this defines no kernel, so
a call that runs only the vectorised window (the CPU's one-call Bezier) never defines the
Bezier's kernels (about 0.25 s)."""

import functools
from typing import Any, NamedTuple

import warp as wp

from .._math import (
    DEFAULT_HANDLE_FRACTION,
    q_bezier_poly_near,
    q_conj,
    q_exp_vector,
    q_exp_vector_poly,
    q_hemisphere,
    q_log_vector,
    q_log_vector_poly,
    q_mul,
    q_select,
)


# ---------------------------------------------------------------- sampling
# The Bezier's families for lookup's loop skeletons (sampling_kernel): segment i runs q_i,
# a_i, b_{i+1}, q_{i+1} (keys already hemisphere-aligned).
@functools.cache
def control_points(bezier):
    """The evaluation of a Bezier bezier(p0, p1, p2, p3, t) (layout "handles")."""

    @wp.func
    def evaluate_control_points(segment: Any, u: wp.float64):
        p0 = segment[0]
        if u == wp.float64(0.0):  # on a key, or held: the key (the curve's value there, but a zero's sign)
            return p0
        return bezier(p0, segment[1], segment[2], segment[3], type(p0[3])(u))

    return evaluate_control_points


@functools.cache
def arc_tables(bezier_arcs):
    """The evaluation of an arc-table Bezier bezier_arcs(p0, p1, p2, r01, r12, r23, w, t)
    (layout "bezier_arcs")."""

    @wp.func
    def evaluate_arc_tables(segment: Any, u: wp.float64):
        w = segment[6]
        return bezier_arcs(segment[0], segment[1], segment[2], segment[3], segment[4], segment[5], w, type(w[0])(u))

    return evaluate_arc_tables


@wp.func
def blended_velocity(q: Any, lm: Any, lp: Any, hm: wp.float64, hp: wp.float64):
    """w_n of key q from its segments' logs (time_rule): lm the rotation from the key before
    to q, over hm, lp that from q to the next, over hp; w = (hp vm + hm vp) / (hm + hp) with
    vm = lm / hm and vp = lp / hp, or vp or vm alone where hm or hp is 0 (an end: that
    segment's log is not read)."""
    s0 = q[3] - q[3]
    none = q * s0
    zero = wp.float64(0.0)
    # selects, not branches: the CPU's vectorised window kernel runs this too (an interval
    # 0 divides into an inf that is not selected)
    vp = q_select(hp > zero, lp * (type(s0)(1.0) / type(s0)(hp)), none)
    vm = q_select(hm > zero, lm * (type(s0)(1.0) / type(s0)(hm)), none)
    both = (vm * type(s0)(hp) + vp * type(s0)(hm)) * (type(s0)(1.0) / type(s0)(hp + hm))
    return q_select(hm > zero and hp > zero, both, vp + vm)


class TimeRule(NamedTuple):
    """The "time" handle rule's Warp functions for one choice of log and exp (time_rule)."""

    segment_log: Any
    handle_at: Any


def time_rule(log_vector, exp_vector) -> TimeRule:
    """The "time" handle rule's pieces with the quaternion log and exp given (closures, so
    that every form shares one body): a TimeRule.

    Key q_n's velocity w_n is blended_velocity of its segments' logs: v- = log(q_{n-1}^-1
    q_n) / h_{n-1} and v+ = log(q_n^-1 q_{n+1}) / h_n, w = (h_n v- + h_{n-1} v+) / (h_{n-1} +
    h_n), the slope of the parabola through the three keys (v+ or v- alone at an end).
    segment_log(q, nxt) is log(q^-1 nxt), the rotation from q to nxt; one segment's log
    serves both its keys, and log(nxt^-1 q) would be its negative to the bit (the same
    products with their signs flipped; both logs are odd in the vector part).
    handle_at(q, w, step) is q exp(step w): a_n = handle_at(q_n, w_n, fraction h_n) and b_n =
    handle_at(q_n, w_n, -fraction h_{n-1}); with fraction 1/3 the curve leaves and enters
    every key with velocity w_n in time, on both sides.
    """

    @wp.func
    def segment_log(q: Any, nxt: Any):
        return log_vector(q_mul(q_conj(q), nxt))

    @wp.func
    def handle_at(q: Any, w: Any, step: wp.float64):
        # the logs' real parts are ln|q| = 0 of unit keys, left out (the same bits as q_log
        # and q_exp give: exp(0) is 1)
        return q_mul(q, exp_vector(w * type(q[3])(step)))

    return TimeRule(segment_log, handle_at)


#: the "time" rule with the logs and exps of libm (float64 keys), and for float32 keys by
#: polynomial where those hold (the log of neighbours within 90 degrees, the exp of
#: arguments under pi/4), libm elsewhere: 1.5-1.6x a key, the same error
TIME_RULE = time_rule(q_log_vector, q_exp_vector)
TIME_RULE_POLY = time_rule(q_log_vector_poly, q_exp_vector_poly)

#: the handle fraction of the windowed evaluation (the default, 1/3)
WINDOW_FRACTION = wp.constant(wp.float64(DEFAULT_HANDLE_FRACTION))


def window_evaluation(bezier, rule: TimeRule):
    """The evaluation of a segment from its window of keys (layout "key_window"), the time
    rule's handles made where the sample is, at the default fraction: the segment's a_i and
    b_{i+1} from q_{i-1}..q_{i+2}, hemisphere-aligned to q_i, then bezier(q_i, a_i, b_{i+1},
    q_{i+1}); the segment's own log serves both handles (three logs, not four). The same
    bits as the handle tables' curve but for the sign (the tables align along every key),
    for calls that sample under a frame a key once (plan handles "window"): no alignment
    pass, no handles of keys no sample needs, no tables."""
    segment_log, handle_at = rule.segment_log, rule.handle_at

    @wp.func
    def evaluate_window(segment: Any, u: wp.float64):
        q0 = segment[1]
        if u == wp.float64(0.0):  # on a key, or held: the key (the curve's value there, but a zero's sign)
            return q0
        qm = q_hemisphere(q0, segment[0])
        q1 = q_hemisphere(q0, segment[2])
        q2 = q_hemisphere(q1, segment[3])
        hm = segment[4]
        h0 = segment[5]
        hp = segment[6]
        zero = wp.float64(0.0)
        l0 = segment_log(q0, q1)
        lm = l0  # read only where its interval is not 0
        lp = l0
        if hm > zero:
            lm = segment_log(qm, q0)
        if hp > zero:
            lp = segment_log(q1, q2)
        a = handle_at(q0, blended_velocity(q0, lm, l0, hm, h0), WINDOW_FRACTION * h0)
        b = handle_at(q1, blended_velocity(q1, l0, lp, h0, hp), -WINDOW_FRACTION * h0)
        return bezier(q0, a, b, q1, type(q0[3])(u))

    return evaluate_window


#: the window's evaluation of the CPU's one-shot Bezier (plan handles "window"); .gathered
#: runs it branch-free, vectorised, where its polynomials hold, and this where they do not
evaluate_window = window_evaluation(q_bezier_poly_near, TIME_RULE_POLY)
