"""# Flow Coverage

| Import            | `from flowcov_env import parallel_env`; `pettingzoo.make("parallel", "flowcov/Default-v0")` |
|-------------------|---------------------------------------------------------------------------------------------|
| Actions           | Continuous                                                                                  |
| Parallel API      | Yes (native); AEC through `env()`                                                           |
| Agents            | `agents = ["asv_0", ..., "asv_{n-1}"]`                                                      |
| Agents count      | n (8 in every preset)                                                                       |
| Action shape      | (2,)                                                                                        |
| Action values     | [-1, 1]                                                                                     |
| Observation shape | (11 + 2(n - 1),) = (25,) for n = 8, (27,) with the `centroid` extra                         |
| State shape       | (8n + 3m + 3,) = (94,) for n = 8 vessels and m = 9 density kernels                          |

## Description
A fleet of n under-actuated autonomous surface vessels (the 3-DOF model of `docs/model.md` §3) spreads
over a rectangular sea region Q while a spatially uniform, time-varying current w(t) drifts it. Events
happen with a density φ(q) the vessels do not know, a Gaussian mixture (§1). Q is partitioned among the
vessels by least travel cost: Euclidean, or flow-warped, c'(p, q) = U·T with T the straight-line travel
time through the current at speed U (§4), and the team pays the locational coverage cost
H(P) = Σ_i ∫_{W_i} f(p_i, q) φ(q) dq with f = c'². All integrals are midpoint sums on a
`grid_cells × grid_cells` grid.

## Action Space
`Box(-1, 1, (2,), float32)` per vessel. Values outside [-1, 1] are **clipped**; NaN or inf, a wrong shape,
and a missing or extra agent key are **refused** with `ValueError` naming the agent; anything but integers
and floats (strings, objects, complex numbers, whose imaginary part would be lost, and booleans, which are a
mask rather than an action) with `flowcov_env.env.InputTypeError` (a `TypeError` that is also a
`ValueError`). Every method and property that reads the episode raises `RuntimeError` before `reset()`.

| `action_mode`        | index 0                                        | index 1                                   |
|----------------------|------------------------------------------------|-------------------------------------------|
| `"thrust"` (default) | τ_u = a₀·thrust_max (N)                        | τ_r = a₁·torque_max (N·m)                 |
| `"velocity"`         | u* = a₀·speed_setpoint_max (m/s), ¼ astern     | r* = a₁·yaw_rate_setpoint_max (rad/s)     |
| `"waypoint"`         | waypoint x = p_x + a₀·waypoint.reach (m)       | waypoint y = p_y + a₁·waypoint.reach (m)  |

In velocity mode an inner loop (feedback linearisation on the nominal model, bandwidth `tracking_gain`)
computes the thrust and torque at every physics substep, within the same actuator bounds. In waypoint
mode the action is a displacement in Q's frame (a = 0: stay here), the waypoint is clipped to Q, and one
`step()` spans `waypoint.hold` seconds: at every control period of the hold a line-of-sight law
(`flowcov_env.core.waypoint_setpoints`) asks for a ground velocity towards the waypoint, takes out the
current the vessel measures, and steers through the velocity loop, so that inside the arrival radius
the vessel holds station bow into the current. `env.waypoints` and `infos[a]["waypoint"]` give the
waypoints in metres.

Which mode for what: `thrust` is the paper's controller's interface (it computes τ itself); `velocity`
gives a learner the paper's low-level loop; `waypoint` adds its guidance stage, and is the one the
training recipes use: a 1 s thrust or set-point barely moves the sluggish hull (m_u/d_u = 36 s) next to
the exploration noise of the ~400 decisions after it, while a 10 s waypoint moves it by metres in an
episode of 40 decisions.

## Observation Space
`Box(low, high, (11 + 2(n-1),), float32)` per vessel, laid out by `flowcov_env.observation.ObservationLayout`
(read it by name with `env.observation_layout.unpack(obs, env.observation_scales)`):

| slice | feature | normalisation |
|-------|---------|---------------|
| 0:2   | own position (x, y) | Q mapped to [-1, 1]² |
| 2:4   | heading (cos ψ, sin ψ) | - |
| 4:7   | body velocities u, v, r | u, v / (thrust_max/d_u); r / (torque_max/d_r) |
| 7:9   | current measured at the vessel | / metric speed U |
| 9     | density measured at the vessel φ(p_i) | / max φ on the grid |
| 10:10+2(n-1) | other vessels' positions relative to this one, nearest first | / longer half-side of Q |
| next  | control periods elapsed / max_cycles | - |
| +2 (extra `"centroid"`) | own cell's centroid under the **true** φ, relative | / longer half-side |

Each entry is clipped to its bound: ±4 for position, body velocities and current (a vessel 1.5 sides of Q
outside it), ±8 for relative positions, [-1, 1] for the heading, [0, 1] for density and time.

The default observation carries exactly what the paper's decentralised controller uses (its own state, the
current and density measured where it is, the others' positions). The `centroid` extra is privileged: it
gives the true-density centroid that the paper's controller must estimate from samples.

## State
`state()` (`state_space`, finite bounds), for centralised critics, laid out by
`flowcov_env.observation.StateLayout` (`env.state_layout.unpack(state, env.observation_scales)`): every
vessel's position, heading, body velocities and measured density (normalised as in the observations),
the density's kernel centres (Q → [-1, 1]²) and weights (/ their maximum), w(t)/U and the time fraction:
everything the reward depends on, also when the weights are drawn per episode.

## Rewards
With H_ref = M_Q·|Q|/n (M_Q = ∫_Q φ, |Q| the area; a centroidal Voronoi configuration on a uniform density
has H ≈ 0.16·H_ref), every vessel gets, by `reward`:
* `"team"` (default): -H(P)/H_ref, the same for all;
* `"improvement"`: (H(t-1) - H(t))/H_ref, the same for all;
* `"local"`: -n·H_i/H_ref with H_i the vessel's own cell cost plus an n-th of the unreached points' cost
  (below; the mean over vessels is the team reward);
* `"difference"`: (H_{-i} - H)/H_ref, vessel i's marginal contribution (H_{-i} the cost of the fleet without
  it, n more partitions per step): it changes with vessel i's action exactly as -H does, while most of the
  other vessels' noise cancels; a credit-assignment aid for learners, > 0 for every vessel.
A vessel outside Q also loses `boundary_penalty`·d/√(|Q|/n) per step, d its distance outside Q
(`boundary_penalty_shape="linear"`), or `boundary_penalty`·tanh(d/√(|Q|/n)), never more than
`boundary_penalty` (`"saturating"`). The reward of a step is its **end value**: in waypoint mode H at the
end of the hold (one partition per step; the sum over an episode is then a Riemann sum of ∫H dt at the
hold's spacing). `infos[a]["coverage_cost"]` is H and `infos[a]["normalized_cost"]` H/H_ref; the ranges
each preset's rewards take are measured in `docs/model.md` ("Reward ranges").

With the travel-time metric (`metric={"kind": "reach"}`) a point's cost is f = (U·min(T, T_sat))², saturating at
U·T_sat = 4 diameters of Q, and a point no vessel reaches (water that land cuts off from every vessel) costs
(U·T_sat)²: H is monotone, so reaching less never pays. `infos[a]["unreached_mass"]` is the mass no vessel
reaches and `infos[a]["unreached_cost"]` its part of H. A current whose peak over Q is not below U is refused
(the travel time is not defined against it).

## Land
A current that knows land (`Island`, a `GriddedCurrent` from data) makes it an obstacle: no density mass there,
the travel-time partition goes round it, starts are drawn again until they are at sea, and a vessel whose
physics step would end on land keeps its last position at sea (turning to its new heading, u = v = 0), reported as
`infos[a]["on_land"] = True` for that step (no penalty: the lost motion is the cost).

## Starting State
Vessels at rest (u = v = r = 0) at uniformly random positions in Q with uniformly random headings; the
density (random weights or centres if the scenario asks), the vessel coefficients (± `parameter_spread`)
and a stochastic current's state are drawn from the same seeded generator, `reset(seed=...)`.

## Episode End
No termination. Truncation after `max_cycles` control periods (every agent at once): `env.max_cycles` is
the number of steps, `max_cycles / (waypoint.hold / control_period)` in waypoint mode. A non-finite or
diverging state (|u|, |v| over 50 × the full-thrust speed) raises `SimulationError` before any state is
changed, or, with `on_numerical_failure="truncate"`, ends the episode keeping the last good state (the step's
rewards are that state's: a blow-up never scores better than staying sound), with
`infos[a]["numerical_failure"] = True` and the message in `infos[a]["failure_message"]`. A cost or reward
that comes out non-finite from a sound state (a broken scenario) raises `SimulationError` in either mode,
and so does an episode that cannot start finite (`reset()`).

## Arguments
``parallel_env(scenario="default", render_mode=None, max_cycles=None, **overrides)``

* `scenario`: a preset of `flowcov_env.SCENARIOS` (`default`, `still_water`, `strong_current`, `gauss_markov`,
  `zuo2016`, ...), `"dataset"` with its data (`current={"kind": "gridded", "path": ...}`, docs/data.md), or a
  `ScenarioConfig`.
* `render_mode`: `None`, `"rgb_array"` (uint8 H×W×3) or `"human"` (a matplotlib window). A frame shows the
  density, the cells, the vessels and their tracks; a spatial current as arrows of w(q, t) coloured by speed
  (cmocean's `speed` map when installed), land in solid colour.
* `max_cycles`: control periods per episode (overrides the preset's).
* `**overrides`: any `ScenarioConfig` field, nested sections by dict (`vessel={"thrust_max": 2.0}`,
  `waypoint={"hold": 5.0}`); unknown keys are refused.

The batched form of the same step, B copies in arrays, is `flowcov_env.BatchedFlowCoverageEnv`.

## Version History
* v0: initial release (the waypoint action mode, the saturating penalty and the density in `state()` were
  added without changing the other modes' results: see CHANGELOG.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from flowcov_env import core
from flowcov_env.core import DIVERGENCE_FACTOR, StepModel
from flowcov_env.density import mixture_density
from flowcov_env.observation import ObservationLayout, ObservationScales, StateLayout
from flowcov_env.partition import CellStatistics, Grid, require_at_sea
from flowcov_env.scenarios import ScenarioConfig, make_scenario
from flowcov_env.simulation import (
    InputTypeError,
    Simulation,
    SimulationError,
    real_array,
    validate_points,
    validate_seed,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "FlowCoverageEnv",
    "InputTypeError",
    "SimulationError",
    "parallel_env",
    "env",
    "raw_env",
    "DIVERGENCE_FACTOR",
    "validate_action_dict",
    "resolve_config",
]


def resolve_config(scenario: str | ScenarioConfig, max_cycles: int | None, overrides: dict[str, Any]) -> ScenarioConfig:
    """The scenario config from a preset name or a config, with ``max_cycles`` and keyword overrides."""
    if max_cycles is not None:
        overrides["max_cycles"] = max_cycles
    if isinstance(scenario, ScenarioConfig):
        return scenario.replace(**overrides)
    if isinstance(scenario, str):
        return make_scenario(scenario, **overrides)
    raise TypeError(f"scenario must be a preset name or a ScenarioConfig, got {type(scenario).__name__}")


def validate_action_dict(actions: Any, agents: list[str]) -> FloatArray:
    """One (n, 2) float64 array from a dict of per-agent actions, clipped to [−1, 1]; refuses with
    ``ValueError`` naming the agent missing or extra keys, a wrong shape, NaN or inf, and with
    :class:`InputTypeError` a non-dict or an action of anything but integers and floats.
    """
    if not isinstance(actions, Mapping):
        raise InputTypeError(f"actions must be a dict keyed by agent, got {type(actions).__name__}")
    out = None
    if len(actions) == len(agents) and all(a in actions for a in agents):
        values = [actions[a] for a in agents]
        # the fast path: real arrays (a bool or complex one among them would be upcast by the stacking)
        if all(isinstance(v, np.ndarray) and v.dtype.kind in "iuf" for v in values):
            try:
                out = np.array(values, dtype=np.float64)
            except ValueError:
                out = None
            if out is not None and (out.shape != (len(agents), 2) or not np.isfinite(out).all()):
                out = None
    if out is None:
        missing = [a for a in agents if a not in actions]
        extra = [a for a in actions if a not in agents]
        if missing or extra:
            raise ValueError(f"actions must have exactly the live agents' keys: missing {missing}, unexpected {extra}")
        out = np.empty((len(agents), 2))
        for index, agent in enumerate(agents):
            value = real_array(actions[agent], f"action of {agent!r}")
            if value.shape != (2,):
                raise ValueError(f"action of {agent!r} must have shape (2,), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"action of {agent!r} contains NaN or inf: {value.tolist()}")
            out[index] = value
    return np.clip(out, -1.0, 1.0, out=out)


class FlowCoverageEnv(ParallelEnv):
    """The flow-warped coverage environment; the module docstring is its documentation."""

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": "flowcov_v0",
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | ScenarioConfig = "default",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and not isinstance(render_mode, str):
            raise InputTypeError(f"render_mode must be a string or None, got {type(render_mode).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        config = resolve_config(scenario, max_cycles, overrides)
        self.config: ScenarioConfig = config
        self.render_mode = render_mode
        #: env steps per episode (control periods / the periods one waypoint step spans)
        self.max_cycles: int = config.max_cycles // config.hold_periods
        model = StepModel(config)
        self.grid: Grid = model.grid
        self.possible_agents = [f"asv_{i}" for i in range(config.n_vessels)]
        self.agents: list[str] = []
        self.simulation = Simulation(model, 1, self.possible_agents)
        self.observation_layout: ObservationLayout = model.observation_layout
        self.state_layout: StateLayout = model.state_layout
        self._observation_space = spaces.Box(*self.observation_layout.bounds(), dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = spaces.Box(*self.state_layout.bounds(), dtype=np.float32)
        self._renderer: Any = None
        self._tracks: list[FloatArray] = []

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``seed`` (an int ≥ 0, numpy integers too) re-seeds the generator, None continues it."""
        simulation = self.simulation
        seed = validate_seed(seed)
        self.agents = []
        simulation.reset([seed])
        self.agents = list(self.possible_agents)
        self._tracks = [simulation.eta[0, :, :2].copy()]
        observations = self._observe()
        infos = self._infos(numerical_failure=False)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self.simulation.require_episode("step()")
        if not self.agents:
            raise RuntimeError("the episode has ended (all agents truncated); call reset()")
        action = validate_action_dict(actions, self.agents)
        outcome = self.simulation.step(action[None])
        failed = bool(outcome.failed[0])
        observations = self._observe()
        infos = self._infos(numerical_failure=failed)
        if failed:
            for info in infos.values():
                info["failure_message"] = outcome.message
        else:
            self._tracks.append(self.simulation.eta[0, :, :2].copy())
        rewards = dict(zip(self.possible_agents, outcome.rewards[0].tolist(), strict=True))
        truncated = bool(outcome.ended[0])
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> NDArray[np.float32]:
        """Global state for centralised critics (``state_space``), laid out by
        :class:`~flowcov_env.observation.StateLayout`: the vessels, the density's kernel centres and
        weights, the current and the time fraction.
        """
        self.simulation.require_episode("state()")
        return self.simulation.state()[0]

    def render(self, mode: str | None = None) -> NDArray[np.uint8] | None:
        """An RGB frame (``"rgb_array"``), a drawn window (``"human"``, returns None); with ``render_mode=None``
        a warning and None, as gymnasium's environments do. ``"human"`` without a display (matplotlib falls back
        to its ``agg`` backend, which opens no window) warns once, at the first frame, and returns None: use
        ``"rgb_array"`` for the frames.

        ``mode`` is what wrappers of the older API pass (RLlib's ``ParallelPettingZooEnv.render()`` passes the
        env's own ``render_mode``): None or the env's ``render_mode``; the mode is fixed at construction.
        """
        if mode is not None and mode != self.render_mode:
            raise ValueError(
                f"render(mode={mode!r}): the render mode is fixed at construction (render_mode={self.render_mode!r})"
            )
        if self.render_mode is None:
            logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human'", stacklevel=2)
            return None
        self.simulation.require_episode("render()")
        if self._renderer is None:
            from flowcov_env.rendering import CoverageRenderer

            self._renderer = CoverageRenderer(self, interactive=self.render_mode == "human")
        frame = self._renderer.draw()
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """What ``pickle`` and ``copy.deepcopy`` keep: everything but the renderer (a matplotlib figure, which
        neither can copy), made again by the next :meth:`render`. The copy continues the episode bit for bit.
        """
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # ------------------------------------------------------------------ public analysis API
    @property
    def region(self) -> tuple[float, float, float, float]:
        """Q = (x_min, x_max, y_min, y_max), m."""
        return self.config.region

    def _episode(self, what: str) -> Simulation:
        """The simulation, once :meth:`reset` has begun an episode (``RuntimeError`` naming ``what`` before)."""
        self.simulation.require_episode(what)
        return self.simulation

    @property
    def time(self) -> float:
        """The episode's clock, s."""
        return float(self._episode("time").time[0])

    @property
    def cycle(self) -> int:
        """Control periods elapsed in the episode."""
        return int(self._episode("cycle").cycle[0])

    @property
    def observation_scales(self) -> ObservationScales:
        """The divisors of this episode's observations (:class:`~flowcov_env.observation.ObservationScales`)."""
        simulation = self._episode("observation_scales")
        return core.observation_scales(simulation.model, float(simulation.density_peak[0]))

    def density(self, points: FloatArray) -> FloatArray:
        """The true φ at ``points`` (..., 2) m of the current episode."""
        self._episode("density()")
        points = validate_points(points, "points")
        centres, sigmas, weights = self.kernel_parameters
        return mixture_density(points.reshape(-1, 2), centres, sigmas, weights).reshape(points.shape[:-1])

    def current(self, points: FloatArray, t: float | None = None) -> FloatArray:
        """The current w (m/s) at ``points`` (..., 2) m and time ``t`` s (default: now; a random current's state)."""
        simulation = self._episode("current()")
        points = validate_points(points, "points")
        if t is not None:
            time = real_array(t, "t")
            if time.shape != () or not np.isfinite(time):
                raise ValueError(f"t must be one finite time in s (or None: now), got {t!r}")
            t = float(time)
        flat = points.reshape(-1, 2)
        w = self.config.current.velocity(simulation.current_state[0], flat, self.time if t is None else t)
        return np.asarray(w).reshape(points.shape)

    def coverage_cost(self, positions: FloatArray) -> float:
        """H(P) (4) for vessel ``positions`` (n, 2) m with the scenario's metric at the present time."""
        self._episode("coverage_cost()")
        return float(self.partition_statistics(positions).total_cost)

    def partition_statistics(self, positions: FloatArray | None = None) -> CellStatistics:
        """Labels, masses, centroids and cell costs for ``positions`` (n, 2) m (the vessels' by default)."""
        simulation = self._episode("partition_statistics()")
        if positions is None:
            return core.unbatched(simulation.stats)
        positions = validate_points(positions, "positions", count=self.config.n_vessels)
        require_at_sea(self.config.current, positions)
        return core.unbatched(simulation.partition(positions[None]))

    @property
    def vessel_states(self) -> tuple[FloatArray, FloatArray]:
        """Copies of η (n, 3) and ν (n, 3)."""
        simulation = self._episode("vessel_states")
        return simulation.eta[0].copy(), simulation.nu[0].copy()

    @property
    def density_grid(self) -> FloatArray:
        """φ at the grid points (C,), the quadrature the cost uses."""
        return self._episode("density_grid").density[0]

    @property
    def kernel_parameters(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Kernel centres (m, 2) m, widths σ (m,) m and the true weights a (m,) of this episode."""
        simulation = self._episode("kernel_parameters")
        return simulation.centres[0], simulation.model.sigmas, simulation.weights[0]

    @property
    def cost_reference(self) -> float:
        """H_ref = M_Q·|Q|/n, the reward's normalisation."""
        return float(self._episode("cost_reference").cost_reference[0])

    @property
    def tracks(self) -> FloatArray:
        """Positions at every step so far, (steps + 1, n, 2) m."""
        self._episode("tracks")
        return np.asarray(self._tracks)

    def recent_tracks(self, steps: int) -> FloatArray:
        """Positions at the last ``steps`` + 1 steps at most, (≤ steps + 1, n, 2) m (what a frame draws)."""
        self._episode("recent_tracks")
        return np.asarray(self._tracks[-(steps + 1) :])

    @property
    def control_effort(self) -> FloatArray:
        """∫ (τ_u/τ_u,max)² + (τ_r/τ_r,max)² dt per vessel so far, s."""
        return self._episode("control_effort").effort[0].copy()

    @property
    def last_inputs(self) -> FloatArray:
        """Thrust and torque averaged over the last control period, (n, 2) in N and N·m."""
        return self._episode("last_inputs").last_tau[0].copy()

    @property
    def waypoints(self) -> FloatArray:
        """The vessels' present waypoints, (n, 2) m (their start positions until a waypoint step)."""
        return self._episode("waypoints").targets[0].copy()

    # ------------------------------------------------------------------ internals
    def _observe(self) -> dict[str, NDArray[np.float32]]:
        return dict(zip(self.possible_agents, self.simulation.observe()[0], strict=True))

    def _infos(self, numerical_failure: bool) -> dict[str, dict[str, Any]]:
        arrays = self.simulation.infos(np.array([numerical_failure]))
        cost, normalized = float(arrays["coverage_cost"][0]), float(arrays["normalized_cost"][0])
        cell_costs, masses = arrays["cell_cost"][0].tolist(), arrays["cell_mass"][0].tolist()
        positions, centroids, waypoints = arrays["position"][0], arrays["centroid"][0].copy(), arrays["waypoint"][0]
        on_land = arrays["on_land"][0].tolist()
        unreached_mass, unreached_cost = float(arrays["unreached_mass"][0]), float(arrays["unreached_cost"][0])
        return {
            agent: {
                "coverage_cost": cost,
                "normalized_cost": normalized,
                "cell_cost": cell_costs[i],
                "position": positions[i],
                "cell_mass": masses[i],
                "centroid": centroids[i],
                "waypoint": waypoints[i],
                "numerical_failure": numerical_failure,
                "on_land": on_land[i],
                "unreached_mass": unreached_mass,
                "unreached_cost": unreached_cost,
            }
            for i, agent in enumerate(self.possible_agents)
        }


def parallel_env(**kwargs: Any) -> FlowCoverageEnv:
    return FlowCoverageEnv(**kwargs)


def env(**kwargs: Any):
    return parallel_to_aec(parallel_env(**kwargs))


# The package rebinds ``flowcov_env.env`` to the AEC factory, so the factories carry the documentation:
# ``help(flowcov_env.env)`` and ``help(flowcov_env.parallel_env)`` print this module's docstring.
parallel_env.__doc__ = "The native parallel environment.\n\n" + __doc__
env.__doc__ = "The AEC form, through PettingZoo's ``parallel_to_aec`` (order-enforcing).\n\n" + __doc__

raw_env = FlowCoverageEnv
