r"""An independent reference for EP activation times on a cable: a fine 1D finite-volume
method-of-lines solve of the same four equations (:mod:`parallel_gut.ep.model`), integrated
with scipy's stiff BDF at tight tolerances.

The slab of ``ep-cable`` is 0.4 cm across with no-flux sides and a stimulus that does not vary
across it, so its solution is uniform across and the 1D cable equations are the same
problem. Nothing here shares code with the finite-element model: a cell-centred grid of N
cells on [0, L], the second-order three-point Laplacian with mirror (no-flux) ends, the
reaction at the cell centres, and the stimulus as the exact cell average of the indicator
of s < s_extent (so the stimulated length is exact on any grid), switched on and off by
integrating the intervals between its switching times separately. Activation times are the
upward crossings of the threshold by u_s at the probe positions (linear interpolation
between the two neighbouring cell centres), located by solve_ivp's event root finding on
its dense output.

:func:`cable_activation_reference` returns them; its error is second order in the cell
width (tests/test_ep.py and ``bench ep-convergence`` check it by halving N).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from parallel_gut.config import EPConfig


def _cable_operators(cfg: EPConfig, length_cm: float, cells: int, diffusion_scale: float = 1.0):
    """(centres, stimulus cell fractions, eps_i per cell, diffusion matrix on the
    interleaved unknowns 4 i + c; both layers' D times ``diffusion_scale``)."""
    h = length_cm / cells
    edges = np.linspace(0.0, length_cm, cells + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    extent = cfg.stimulus.s_extent_cm
    fraction = np.clip((np.minimum(edges[1:], extent) - edges[:-1]) / h, 0.0, 1.0)
    eps_icc = cfg.eps_icc_proximal + (cfg.eps_icc_distal - cfg.eps_icc_proximal) * np.clip(
        centres / length_cm, 0.0, 1.0)
    lap = sp.diags([np.ones(cells - 1), -2.0 * np.ones(cells), np.ones(cells - 1)],
                   [-1, 0, 1], format="lil")
    lap[0, 0] = lap[-1, -1] = -1.0        # no flux through the ends
    lap = lap.tocsr() / h**2
    weights = diffusion_scale * np.array([cfg.smc.diffusivity_cm2_s, 0.0,
                                          cfg.icc.diffusivity_cm2_s, 0.0])
    diffusion = sp.kron(lap, sp.diags(weights), format="csr")
    return centres, fraction, eps_icc, diffusion


def _probe_events(centres, probes, threshold: float) -> list:
    """solve_ivp events: u_s at each probe (linear between the neighbouring centres) crossing
    ``threshold`` upwards."""
    right = np.clip(np.searchsorted(centres, probes), 1, len(centres) - 1)
    w_right = np.clip((probes - centres[right - 1]) / (centres[right] - centres[right - 1]),
                      0.0, 1.0)

    def probe_event(k):
        i0, w = right[k] - 1, w_right[k]

        def event(t, y, stim):
            return (1.0 - w) * y[4 * i0] + w * y[4 * i0 + 4] - threshold
        event.direction = 1.0
        return event
    return [probe_event(k) for k in range(len(probes))]


def cable_activation_reference(cfg: EPConfig, length_cm: float, probes_cm, t_end_s: float,
                               cells: int = 2000, rtol: float = 1e-9, atol: float = 1e-11,
                               initial_state=(0.0, 0.0, 0.0, 0.0), sac=(0.0, 0.0),
                               diffusion_scale: float = 1.0) -> np.ndarray:
    """First activation time [s] (u_s crossing ``cfg.activation_threshold`` upwards) at each
    probe position s [cm] of a cable of length ``length_cm`` with the EP parameters ``cfg``
    (its zone factors do not apply: a healthy cable), from a uniform ``initial_state``
    (u_s, v_s, u_i, v_i); NaN where u_s did not cross before ``t_end_s``. ``sac``: (g, E) of a
    uniform stretch-activated current -g (u_s - E) in du_s/dt (g = g_sac <lambda - 1>_+, see
    ep/stretch_activated.py); ``diffusion_scale``: D's factor along a uniformly deformed
    cable in reference coordinates (J / lambda^2 of D_eff = J F^-1 D F^-T)."""
    smc, icc, st = cfg.smc, cfg.icc, cfg.stimulus
    if cfg.coupling == "diffusive":
        c_s, c_i = -smc.gap_junction_1_s, icc.gap_junction_1_s
    else:
        c_s, c_i = smc.gap_junction_1_s, -icc.gap_junction_1_s
    centres, fraction, eps_icc, diffusion = _cable_operators(cfg, length_cm, cells,
                                                             diffusion_scale)
    def rhs(t, y, stim):
        U = y.reshape(-1, 4)
        us, vs, ui, vi = U.T
        R = np.empty_like(U)
        R[:, 0] = smc.k * us * (us - smc.a) * (1.0 - us) - vs + c_s * (us - ui) \
            - sac[0] * (us - sac[1])
        R[:, 1] = cfg.eps_smc * (smc.lam * (us - smc.beta) - vs)
        R[:, 2] = icc.k * ui * (ui - icc.a) * (1.0 - ui) - vi + c_i * (us - ui) + stim
        R[:, 3] = eps_icc * (icc.lam * (ui - icc.beta) - vi)
        return R.ravel() + diffusion @ y

    def jac(t, y, stim):
        U = y.reshape(-1, 4)
        us, ui = U[:, 0], U[:, 2]
        n = len(U)
        J = np.zeros((n, 4, 4))
        J[:, 0, 0] = smc.k * (-3 * us**2 + 2 * (1 + smc.a) * us - smc.a) + c_s - sac[0]
        J[:, 0, 1] = -1.0
        J[:, 0, 2] = -c_s
        J[:, 1, 0] = cfg.eps_smc * smc.lam
        J[:, 1, 1] = -cfg.eps_smc
        J[:, 2, 0] = c_i
        J[:, 2, 2] = icc.k * (-3 * ui**2 + 2 * (1 + icc.a) * ui - icc.a) - c_i
        J[:, 2, 3] = -1.0
        J[:, 3, 2] = eps_icc * icc.lam
        J[:, 3, 3] = -eps_icc
        return sp.block_diag(list(J), format="csr") + diffusion

    probes = np.atleast_1d(np.asarray(probes_cm, float))
    events = _probe_events(centres, probes, cfg.activation_threshold)
    y = np.tile(np.asarray(initial_state, float), cells)
    switches = sorted({st.start_s, st.start_s + st.duration_s}) if st.amplitude else []
    stops = [s for s in switches if 0.0 < s < t_end_s] + [t_end_s]
    first = np.full(len(probes), np.nan)
    t0 = 0.0
    for stop in stops:
        middle = 0.5 * (t0 + stop)
        on = bool(st.amplitude) and st.start_s <= middle < st.start_s + st.duration_s
        stim = st.amplitude * fraction if on else np.zeros(cells)
        sol = solve_ivp(rhs, (t0, stop), y, method="BDF", jac=jac, args=(stim,),
                        rtol=rtol, atol=atol, events=events)
        if sol.status < 0:
            raise RuntimeError(f"reference cable solve failed: {sol.message}")
        for k, times in enumerate(sol.t_events):
            if len(times) and np.isnan(first[k]):
                first[k] = times[0]
        y, t0 = sol.y[:, -1], stop
    return first
