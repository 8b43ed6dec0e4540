"""When each parameter can act: the built-in families' rules (docs/algorithms.md sections 2.3, 3.11).

Two things per family, both optional members of the family protocol (:mod:`.family`):

* ``ACTS``, ``{key: text}``: when a parameter can change what a run does, whatever the
  configuration (what ``iaes params ALGO`` prints);
* ``inert(values, capacities) -> {key: Inert}``: for one validated configuration, the
  parameters whose value cannot change a record (``'inert'``) or can change one only
  through a rare path (``'rare'``), each with the reason, written from the configuration's
  own values. ``iaes sweep --dry-run`` warns when a grid varies one of them.

"Cannot change a record" is exact, except where a reason says "up to rounding" (a
comparison between values that the parameter scales together, section 3.11).
"""
from __future__ import annotations

import math
from typing import NamedTuple


class Inert(NamedTuple):
    """A parameter that cannot act (``level = 'inert'``) or acts only through a rare path
    (``'rare'``) in one configuration, and why."""

    level: str
    reason: str


ONE_PLUS_ONE_ACTS = {
    "sigma_init": "the first challenger, and the cycle until the first promotion",
    "sigma_min": "every promotion and every failure",
    "sigma_max": "every promotion and every failure",
    "weight_bound": "every mutation",
    "p_reeval": "after every challenger evaluation",
    "recovery_steps": "every evaluation",
}

IAES_ACTS = {
    "epsilon": "every generation (creation) and the scale of the stimulation",
    "C0": "only through C_cap / C0 (eq. C is multiplicative; default C_cap = 10 * C0 makes C0 inert), and "
          "only where C is read: region eviction, select = stimulation, re-selection, HoF eviction",
    "C_cap": "only when eq. C would raise a C above it, and only where C is read",
    "R_max": "exhaustion, and with a HoF the eviction order and re-selection; needs use_resource",
    "lambda_ch": "with p_reeval > 0: the values in a champion window (eq. C, degradation, the estimate)",
    "lambda_mut": "only through eq. R: needs beta > 0, use_resource and a finite R_max",
    "alpha": "only through eq. C (a trend needs two champion-window values: p_reeval > 0, lambda_ch >= 2), "
             "and only where C is read; with hof_size = 1 and select = nearest only by region eviction",
    "beta": "after a failed mutant with a rising mutant window (lambda_mut >= 2); needs use_resource and "
            "a finite R_max",
    "eta": "degradation: needs p_reeval > 0 and lambda_ch >= degrade_min_window; -inf disables it",
    "hof_size": "every promotion (1 replaces the champion); re-selection and HoF eviction need > 1",
    "select": "stimulation: only with two or more regions within epsilon, and only if C varies",
    "new_region_genome": "copy: at every creation but the first (inert with epsilon = inf)",
    "champion_estimate": "every mutant evaluation, once a champion window holds two values "
                         "(p_reeval > 0, lambda_ch >= 2)",
    "use_concentration": "only if eq. C would change a C (alpha > 0, p_reeval > 0, lambda_ch >= 2), "
                         "and only where C is read",
    "use_resource": "every failure (cost, eq. R, exhaustion); inert with R_max = inf",
    "reselect": "at a re-selection (degradation or exhaustion) in a Hall of Fame (hof_size > 1)",
    "degrade_min_window": "degradation: needs p_reeval > 0, eta > -inf and lambda_ch >= 2",
    "promoted_concentration": "every promotion, if C varies (eq. C acts), and only where C is read",
    "sigma_init": "new regions and restarts (a re-selection that finds no other antibody)",
    "sigma_min": "every promotion and the sigma cycle",
    "sigma_max": "the sigma cycle (every failure)",
    "weight_bound": "every mutation",
    "p_reeval": "after every mutant evaluation and every degradation",
    "recovery_steps": "every evaluation",
    "max_regions": "only when a new region is needed and every slot is in use (region_evicted counts it)",
    "hof_capacity": "never a record: the compiled slots per region (slots at or above hof_size stay unused)",
}


def iaes_inert(values: dict, capacities: dict, generations: int | None = None) -> dict[str, Inert]:
    """The parameters of one validated iAES / iAES-HoF configuration (``values``, ``capacities``)
    that cannot change a record, or can only through a rare path (docs/algorithms.md
    section 3.11), for runs of ``generations`` (None: not known): ``{key: Inert}``."""
    v = values
    out: dict[str, Inert] = {}

    def inert(key, reason):
        out.setdefault(key, Inert("inert", reason))

    def rare(key, reason):
        out.setdefault(key, Inert("rare", reason))

    one_region = math.isinf(v["epsilon"])
    k = capacities["max_regions"]  # a generation creates one region at most (section 3.2): G <= K never evicts
    no_eviction = (generations is not None and k >= generations
                   and f"{generations} generations create at most {generations} regions: all fit in {k} slots")
    hof = v["hof_size"] > 1
    coins = v["p_reeval"] > 0
    # a trend, hence eq. C and degradation, needs two values in a champion window: a coin re-evaluation
    if not coins:
        no_trend = "p_reeval = 0: a champion window never holds two values"
    elif v["lambda_ch"] < 2:
        no_trend = "lambda_ch = 1: a champion window holds one value"
    else:
        no_trend = None
    exhausts = v["use_resource"] and math.isfinite(v["R_max"])
    degrades = no_trend is None and v["lambda_ch"] >= v["degrade_min_window"] and v["eta"] > -math.inf

    # concentration (section 3.11, Concentration): what changes C, and where C is read
    if not v["use_concentration"]:
        c_fixed = "use_concentration = off: every C stays C0"
    elif v["alpha"] == 0:
        c_fixed = "alpha = 0: eq. C leaves every C at C0"
    else:
        c_fixed = no_trend and f"{no_trend}, so eq. C never changes a C (every C stays C0)"
    if (v["select"] == "stimulation" and not one_region) or hof:
        c_unread = c_rare = None  # read by stimulation, re-selection or HoF eviction
    elif one_region:
        c_unread, c_rare = "with one region (epsilon = inf) and hof_size = 1 nothing reads C", None
    elif no_eviction:
        c_unread, c_rare = (f"with hof_size = 1 and select = nearest C is read only by region eviction, and "
                            f"{no_eviction}"), None
    else:
        c_unread, c_rare = None, (f"with hof_size = 1 and select = nearest C is read only by region eviction, "
                                  f"when a new region is needed and all {capacities['max_regions']} region "
                                  f"slots are in use")
    concentration_keys = ("alpha", "C0", "C_cap", "use_concentration", "promoted_concentration")
    for key in concentration_keys:
        if c_unread:
            inert(key, c_unread)
    if not v["use_concentration"]:
        inert("alpha", "use_concentration = off: eq. C is skipped")
    if no_trend:
        inert("alpha", f"{no_trend}, so eq. C never sees a trend")
        inert("use_concentration", f"{no_trend}, so eq. C never sees a trend")
    if v["alpha"] == 0:
        inert("use_concentration", "alpha = 0: eq. C leaves every C as it is")
    if c_fixed:
        for key in ("C_cap", "C0", "promoted_concentration"):
            inert(key, c_fixed)
        if not one_region:
            inert("select", f"{c_fixed}, so select = stimulation picks the nearest region (up to ties made by "
                            "rounding)")
    if math.isclose(v["C_cap"], 10.0 * v["C0"], rel_tol=1e-12):
        inert("C0", "C0 acts only through C_cap / C0 (eq. C is multiplicative and every antibody starts at C0), "
                    "and here C_cap = 10 * C0 (the default): changing C0 scales every C and changes no "
                    "comparison (exactly for a power-of-two factor, otherwise up to rounding)")
    if c_rare:
        for key in concentration_keys:
            rare(key, c_rare)

    # resource (section 3.11, Resource)
    if not v["use_resource"]:
        for key in ("R_max", "beta", "lambda_mut"):
            inert(key, "use_resource = off: R stays R_max (no failure cost, no eq. R, no exhaustion)")
    if math.isinf(v["R_max"]):
        for key in ("use_resource", "beta", "lambda_mut"):
            inert(key, "R_max = inf: R stays inf and nothing is ever exhausted")
    if v["lambda_mut"] < 2:
        inert("beta", "lambda_mut = 1: the mutant window never has a trend, so eq. R gives nothing")
    if v["beta"] == 0:
        inert("lambda_mut", "beta = 0: the mutant window's trend acts only through eq. R")

    # degradation and re-selection (sections 3.4, 3.6)
    if no_trend:
        inert("eta", f"{no_trend}: degradation never fires")
        inert("degrade_min_window", f"{no_trend}: degradation never fires")
        inert("champion_estimate", f"{no_trend}: its mean is its last value")
    elif v["lambda_ch"] < v["degrade_min_window"]:
        inert("eta", f"lambda_ch = {v['lambda_ch']} < degrade_min_window = {v['degrade_min_window']}: "
                     "degradation never fires")
    if not coins:
        inert("lambda_ch", no_trend)
    if v["eta"] == -math.inf:
        inert("degrade_min_window", "eta = -inf: degradation never fires")
    if not hof:
        inert("reselect", "hof_size = 1: a re-selection has no other antibody to choose")
    elif not (degrades or exhausts):
        inert("reselect", "nothing triggers a re-selection here (no degradation, no exhaustion)")

    # regions (section 3.2)
    if one_region:
        for key in ("max_regions", "select", "new_region_genome"):
            inert(key, "epsilon = inf: one region")
    elif no_eviction:
        inert("max_regions", f"{no_eviction}, none is evicted")
    elif generations is None:  # with fewer slots than generations it acts when the run needs more regions
        rare("max_regions", f"only when a new region is needed and all {capacities['max_regions']} slots are "
                            "in use (region_evicted counts it)")
    inert("hof_capacity", f"slots at or above hof_size = {v['hof_size']} are never used: it changes the compiled "
                          "shape only")
    return out
