"""The (mu+1)-online EA (Haasdijk, Eiben & Karafotias 2010) as an iaes_jax plugin family.

A worked example of docs/extending.md: a module outside ``iaes_jax`` that follows the
family protocol (``iaes_jax/algos/family.py``) and is registered by the sweep-file key
``plugins = ["examples.mu_plus_one"]``, by ``IAES_PLUGINS=examples.mu_plus_one``, by
``iaes_jax.register_family("mu_plus_one", "examples.mu_plus_one")`` or by an entry point.

The algorithm, as implemented here (docs/extending.md section 4 says what is kept from
the paper and what is simplified):

* a population of ``mu`` genomes (a capacity: static), each with a fitness estimate;
* generations ``0 .. mu - 1`` evaluate the initial members in order (each a random genome),
  each measurement becoming that member's estimate;
* every later generation either re-evaluates a member (with probability ``p_reeval``,
  the paper's rho; the member drawn uniformly), whose estimate becomes the mean of the old
  estimate and the new measurement, or evaluates one offspring: a parent by binary
  tournament on the estimates (or uniformly, ``parent_selection = "uniform"``), Gaussian
  mutation with the population's one step size, and the offspring replaces the member with
  the lowest estimate if its fitness is strictly higher;
* the step size follows the package's sigma cycle (docs/algorithms.md 1.4): ``sigma_min``
  after an offspring replaces a member, the next step of the cycle after one that does not;
* what the run has learned (:func:`champion`) is the member with the highest estimate.

Pure and branch-free (``jnp.where`` and one-hot masks), on unbatched shapes; every draw
comes from the generation's keys (:class:`iaes_jax.algos.common.GenerationKeys`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from iaes_jax.algos.common import Decision, GenerationKeys, mutate, reeval_coin, sigma_on_failure
from iaes_jax.algos.params import COMMON, Param, check_sigmas, param_arrays

FAMILY = "mu_plus_one"  # the family's name in iaes_jax.algos.FAMILIES
ALGORITHMS = {"mu-plus-one": {}}  # algorithm name -> preset overrides (iaes_jax.algos.ALGORITHMS)

PARENT_SELECTION = ("tournament", "uniform")
MU_MAX = 1024  # population capacity bound (static): mu x P floats of state per run

PARAMS = {
    **COMMON,  # sigma_init, sigma_min, sigma_max, weight_bound, p_reeval (rho), recovery_steps
    "p_reeval": Param(0.2, "float", "rho: probability of re-evaluating a member instead of making an offspring "
                      "[Haasdijk 2010; default ours]", lo=0.0, hi=1.0),
    "parent_selection": Param("tournament", "choice", "parent of an offspring: binary tournament on the "
                              "estimates, or uniform [Haasdijk 2010: tournament]", choices=PARENT_SELECTION),
}
CAPACITIES = {
    "mu": Param(10, "int", "population size mu (static: one compile per value) [ours: default]", lo=1,
                cap=MU_MAX),
}


class Params(NamedTuple):
    """Array parameters (each may carry a leading batch axis), fields in ``PARAMS`` order less
    ``recovery_steps`` (the evaluation's: ``iaes_jax.algos.params.EVALUATION``)."""

    sigma_init: jnp.ndarray
    sigma_min: jnp.ndarray
    sigma_max: jnp.ndarray
    weight_bound: jnp.ndarray
    p_reeval: jnp.ndarray  # rho: probability of re-evaluating a member instead of making an offspring
    parent_selection: jnp.ndarray  # int32: index into PARENT_SELECTION


@dataclass(frozen=True)
class Static:
    """Sizes (hashable; a FamilyStatic)."""

    genome_size: int  # P
    mu: int = 10  # population capacity


class State(NamedTuple):
    genomes: jnp.ndarray  # [mu, P] the population
    fitness: jnp.ndarray  # [mu] fitness estimates (-inf for a member not yet evaluated)
    evaluated: jnp.ndarray  # [] int32: initial members evaluated so far (0 .. mu)
    sigma: jnp.ndarray  # [] the population's mutation step size


class Choice(NamedTuple):
    """What :func:`ask` chose, carried to :func:`tell`."""

    initial: jnp.ndarray  # bool: an initial member's first evaluation
    reeval: jnp.ndarray  # bool: a re-evaluation of a member
    member: jnp.ndarray  # int32: the member evaluated (initial or re-evaluation)
    offspring: jnp.ndarray  # [P] the offspring (evaluated when neither flag is set)


def validate(values: dict, capacities: dict, where: str) -> dict:
    """The resolved ``values``, checked against each other (the sigmas): a new dict."""
    check_sigmas(values, where)
    return dict(values)


def make_params(values: dict) -> Params:
    """The array parameters of one validated configuration."""
    return param_arrays(PARAMS, values, Params)


def make_static(configs: list[dict], capacities: dict, genome_size: int, epitope_size: int, steps: int) -> Static:
    """The static config of a batch that shares ``capacities``: P and mu."""
    return Static(genome_size=genome_size, mu=capacities["mu"])


def init(keys: GenerationKeys, params: Params, static: Static) -> State:
    """``mu`` random genomes (every weight uniform in [-1, 1], from ``keys.init``), no estimates,
    ``sigma = sigma_init``."""
    genomes = jax.random.uniform(keys.init, (static.mu, static.genome_size), jnp.float32, -1.0, 1.0)
    return State(genomes=genomes, fitness=jnp.full((static.mu,), -jnp.inf, jnp.float32),
                 evaluated=jnp.int32(0), sigma=jnp.asarray(params.sigma_init, jnp.float32))


def draws(keys: GenerationKeys, mu: int):
    """This generation's draws from ``keys.mutate``: ``(member, a, b, noise key)``, the member to
    re-evaluate and two tournament contestants (each uniform in 0 .. mu - 1, int32) and the key of
    the mutation's noise. (The rho coin is ``keys.coin``'s.) Every draw is made every generation,
    used or not, so the next generations' draws do not depend on what this one chose."""
    pick, noise = jax.random.split(keys.mutate)
    member, a, b = jax.random.randint(pick, (3,), 0, mu, jnp.int32)
    return member, a, b, noise


def ask(state: State, epitope, keys: GenerationKeys, params: Params, static: Static):
    """The genome to evaluate: ``(state, choice, genome [P])`` (the epitope is unused).

    While ``evaluated < mu``: the next initial member. Otherwise, with probability ``p_reeval``,
    a uniformly drawn member; else an offspring of the tournament winner (or a uniform parent)."""
    member, a, b, noise = draws(keys, static.mu)
    initial = state.evaluated < static.mu
    reeval = ~initial & reeval_coin(keys.coin, params.p_reeval)
    winner = jnp.where(state.fitness[b] > state.fitness[a], b, a)  # ties: the first contestant
    parent = jnp.where(params.parent_selection == 0, winner, a)
    offspring = mutate(state.genomes[parent], state.sigma, params.weight_bound, noise)
    member = jnp.where(initial, jnp.minimum(state.evaluated, static.mu - 1), member).astype(jnp.int32)
    genome = jnp.where(initial | reeval, state.genomes[member], offspring)
    return state, Choice(initial, reeval, member, offspring), genome


def tell(state: State, choice: Choice, fitness, keys: GenerationKeys, params: Params, static: Static):
    """Update with the measured ``fitness []``: ``(state, Decision)``.

    Initial member: its estimate := F. Re-evaluation: its estimate := (estimate + F) / 2.
    Offspring: it replaces the member with the lowest estimate (lowest index on ties) if
    ``F`` is strictly higher (then ``sigma := sigma_min``), else sigma takes its next step."""
    slots = jnp.arange(static.mu)
    fitness = jnp.asarray(fitness, jnp.float32)
    measured = choice.initial | choice.reeval
    at = (slots == choice.member) & measured
    value = jnp.where(choice.initial, fitness, 0.5 * (state.fitness[choice.member] + fitness))
    estimates = jnp.where(at, value, state.fitness)
    worst = jnp.argmin(state.fitness).astype(jnp.int32)
    promoted = ~measured & (fitness > state.fitness[worst])
    replace = (slots == worst) & promoted
    genomes = jnp.where(replace[:, None], choice.offspring, state.genomes)
    estimates = jnp.where(replace, fitness, estimates)
    failed = ~measured & ~promoted
    sigma = jnp.where(promoted, params.sigma_min,
                      jnp.where(failed, sigma_on_failure(state.sigma, params.sigma_min, params.sigma_max),
                                state.sigma))
    evaluated = state.evaluated + choice.initial.astype(jnp.int32)
    new = State(genomes, estimates, evaluated, sigma)
    false = jnp.bool_(False)
    decision = Decision(
        ran_champion=measured, region=jnp.int32(0), n_regions=jnp.int32(1), n_antibodies=evaluated,
        estimate=jnp.max(estimates), sigma=sigma, promoted=promoted, degraded=false, exhausted=false,
        created=false, region_evicted=false, antibody_evicted=false,
    )
    return new, decision


def champion(state: State, epitope, params: Params, static: Static) -> jnp.ndarray:
    """What the run has learned: the member with the highest estimate ``[P]`` (lowest index on
    ties; the epitope is unused)."""
    return state.genomes[jnp.argmax(state.fitness)]


def archive(state: dict) -> list[dict]:
    """What ``iaes export`` writes of a run (an optional member): from the run's flat final state
    (numpy ``'genomes'`` [mu, P], ``'fitness'`` [mu], ``'evaluated'``, ``'sigma'``), one entry
    without regions: the champion (:func:`champion`'s member) and, as its Hall of Fame, the other
    members that have an estimate, by index."""
    import numpy as np

    fitness = np.asarray(state["fitness"])
    best = int(np.argmax(fitness))

    def member(m: int) -> dict:
        return {"slot": m, "genome": state["genomes"][m], "fitness": fitness[m]}

    return [{"region": None, "paratope": None, "visits": None,
             "champion": {**member(best), "sigma": state["sigma"]},
             "hall_of_fame": [member(int(m)) for m in np.flatnonzero(np.isfinite(fitness)) if m != best]}]
