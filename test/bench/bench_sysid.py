"""Identification accuracy and time: MRFT + DNN-MRFT + harmonic refinement (issue 7).

    nice .venv/bin/python test/bench/bench_sysid.py [--plants 20] [--seed 0] [--noise-mm 1.0] [--no-sim]

Linear eq 11 plants (exact discretisation at 1 kHz, seeded white measurement noise): both Table 2
platforms and ``--plants`` drawn log-uniformly from the DNN-MRFT space (K_eq log-uniform in
0.05-0.5), 10 s of MRFT each, h set for a 2.5 cm oscillation at beta -0.5. The shipped protocol (what
sysid_node runs): one continuous 10 s run, beta -0.5 with h for 5 s then beta -0.8 with 1.4 h for 5 s,
identified by identify() (DNN-MRFT + harmonic refinement, then the time-domain output-error fit on
the whole run). Then the project simulator (hdi_detector.sim, nonlinear thrust, 250 Hz mocap with its
noise, the z command delay) on qdrone and qdrone_payload through the live pipeline in process (the
relay on the vehicle, SysidSession; sim.mrft_flight.run_session_on_sim), against its linearisation.
``--dds``: the whole node graph over DDS (see bench_dds).

Targets (issue 7): every parameter within 10 %, G within 5 %, from at most 10 s of oscillation.
G here: eq 23 against the true qdrone with the PD gains each platform flies with (K_P, K_d equal on
both profiles, so the G error is that of K_eq / T1).
Methods compared: the shipped two-experiment run; one 10 s MRFT at beta -0.5 identified by the harmonic
refinement only (the previous shipped method) and by the DNN cell only, and with the time-domain fit.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from hdi_detector.sysid import (DnnMrftModel, MrftConfig, MrftRecord, PlantParams, PlatformParams,
                                frequency_response, identify, normalising_factor_g, simulate_mrft)

QDRONE = PlantParams(0.1415, 0.2776, 0.0224, 0.0656)
PAYLOAD = PlantParams(0.2337, 0.5794, 0.0177, 0.0526)
BETA = -0.5
BETA_SECOND = -0.8
H2_RATIO = 1.4
TARGET_A0_M = 0.025
FLOWN = (40.0, 18.0)   # kp_z, kd_z of both simulator profiles
NAMES = ('k_eq', 't1_s', 't_prop_s', 'tau_s')


def h_for_amplitude(p: PlantParams, beta: float) -> float:
    """Relay amplitude giving TARGET_A0_M by harmonic balance on the true plant (an operator's choice of h)."""
    w = np.linspace(0.3, 80, 40000)
    ph = -np.pi / 2 - np.arctan(p.t1_s * w) - np.arctan(p.t_prop_s * w) - p.tau_s * w
    w0 = w[np.argmin(np.abs(ph - (-np.pi + np.arcsin(beta))))]
    mag = abs(frequency_response(w0, p.k_eq, p.t1_s, p.t_prop_s, p.tau_s))
    return float(TARGET_A0_M * np.pi / (4 * mag))


def g_flown(p: PlantParams, trained: PlantParams = QDRONE) -> float:
    """Eq 23 with the flown PD gains (same on both platforms)."""
    return normalising_factor_g(PlatformParams(trained.k_eq, *FLOWN, trained.t1_s), PlatformParams(p.k_eq, *FLOWN, p.t1_s))


def linear_record(p: PlantParams, beta: float, dur: float, noise: float, rng, h: float) -> MrftRecord:
    cfg = MrftConfig(h=h, beta=beta, noise_band=max(4 * noise, 1e-4))
    t, e, u = simulate_mrft(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, cfg, dur, noise_std=noise, rng=rng)
    return MrftRecord(t, e[0], u[0], h, beta)


def errs(est: PlantParams | None, truth: PlantParams) -> np.ndarray:
    if est is None:
        return np.full(4, np.nan)
    return np.array([getattr(est, n) / getattr(truth, n) - 1 for n in NAMES])


def summarise(label: str, rows: list[np.ndarray], gerr: list[float]) -> None:
    a = np.abs(np.array(rows))
    ok = np.all(a < 0.10, axis=1)
    g = np.abs(np.array(gerr))
    n_ok = int(np.sum(np.all(np.isfinite(a), axis=1)))
    print(f'  {label:<34s} identified {n_ok}/{len(a)} | max|err| K {np.nanmax(a[:, 0]):6.1%} T1 {np.nanmax(a[:, 1]):6.1%} '
          f'Tp {np.nanmax(a[:, 2]):6.1%} tau {np.nanmax(a[:, 3]):6.1%} | median K {np.nanmedian(a[:, 0]):5.1%} '
          f'T1 {np.nanmedian(a[:, 1]):5.1%} Tp {np.nanmedian(a[:, 2]):5.1%} tau {np.nanmedian(a[:, 3]):5.1%} | '
          f'all<10%: {ok.sum()}/{len(ok)} | G max {np.nanmax(g):5.1%}, within 5%: {(g < 0.05).sum()}/{len(g)}')


def two_experiment_records(p: PlantParams, noise: float, rng, dur: float = 10.0, dt: float = 0.001,
                           h2_ratio: float = H2_RATIO) -> list[MrftRecord]:
    """The shipped run on a linear plant: beta -0.5 with h, then BETA_SECOND with h2_ratio h, one continuous run."""
    from hdi_detector.sysid.mrft import MrftRelayBank
    from hdi_detector.sysid.plant_model import LinearPlantBank

    plant = LinearPlantBank(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, dt)
    h = h_for_amplitude(p, BETA)
    recs, y, k = [], np.zeros(1), 0
    for cfg in (MrftConfig(h=h, beta=BETA, noise_band=max(4 * noise, 1e-4)),
                MrftConfig(h=h * h2_ratio, beta=BETA_SECOND, noise_band=max(4 * noise, 1e-4))):
        relay, rows = MrftRelayBank(1, cfg), np.empty((int(round(dur / 2 / dt)), 3))
        for j in range(rows.shape[0]):
            t = k * dt
            e = -y + (rng.normal(0.0, noise, 1) if noise > 0 else 0.0)
            u = relay.update(t, e)
            rows[j] = (t, e[0], u[0])
            y = plant.step(u).copy()
            k += 1
        recs.append(MrftRecord(rows[:, 0], rows[:, 1], rows[:, 2], cfg.h, cfg.beta))
    return recs


def bench_linear(model: DnnMrftModel, n_plants: int, seed: int, noise: float) -> None:
    rng = np.random.default_rng(seed)
    space = model.space
    plants = [('table2 qdrone', QDRONE), ('table2 payload', PAYLOAD)]
    for i in range(n_plants):
        t1, tp, tau = (float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                       for lo, hi in (space.t1_range_s, space.t_prop_range_s, space.tau_range_s))
        plants.append((f'drawn {i}', PlantParams(float(np.exp(rng.uniform(np.log(0.05), np.log(0.5)))), t1, tp, tau)))
    keys = ('shipped', 'harmonic', 'dnn', 'time_one')
    res = {k: [] for k in keys}
    gerr = {k: [] for k in keys}
    times = []
    print(f'linear eq 11 plants: {len(plants)}, noise std {noise * 1e3:.2f} mm, 10 s of MRFT, a0 ~ {TARGET_A0_M} m '
          f'at beta {BETA}; shipped: beta {BETA} 5 s + beta {BETA_SECOND} with {H2_RATIO} h 5 s')
    for name, p in plants:
        h = h_for_amplitude(p, BETA)
        recs = two_experiment_records(p, noise, rng)
        t0 = time.perf_counter()
        r = identify(recs, model)
        times.append(time.perf_counter() - t0)
        one = linear_record(p, BETA, 10.0, noise, rng, h)
        r1 = identify([one], model, time_domain=False)
        r1t = identify([one], model)
        for key, rr, est in (('shipped', r, r.params), ('harmonic', r1, r1.params), ('dnn', r1, r1.dnn_params),
                             ('time_one', r1t, r1t.params)):
            ok = rr.success and est is not None
            res[key].append(errs(est if ok else None, p))
            gerr[key].append(g_flown(est) / g_flown(p) - 1 if ok else np.nan)
        e = res['shipped'][-1]
        print(f'  {name:<15s} K {p.k_eq:.3f} T1 {p.t1_s:.3f} Tp {p.t_prop_s:.4f} tau {p.tau_s:.4f} h {h:6.2f} '
              f'-> err K {e[0]:+6.1%} T1 {e[1]:+6.1%} Tp {e[2]:+6.1%} tau {e[3]:+6.1%} | G {gerr["shipped"][-1]:+.2%} '
              f'| {times[-1]:.2f} s')
    print('summary (linear plants):')
    for key, label in (('shipped', 'two experiments, time-domain [shipped]'), ('harmonic', 'one MRFT, harmonic (before)'),
                       ('dnn', 'one MRFT, DNN cell only'), ('time_one', 'one MRFT, time-domain')):
        summarise(label, res[key], gerr[key])
    t = np.array(times)
    print(f'  identification compute time per run (shipped): median {np.median(t):.2f} s, max {t.max():.2f} s '
          f'(+ 10 s of oscillation), load {os.getloadavg()[0]:.2f}')


def bench_sim(model: DnnMrftModel, seeds: int, h: float) -> None:
    from hdi_detector.sim import load_platform, z_channel_linearisation
    from hdi_detector.sim.mrft_flight import run_session_on_sim

    first = MrftConfig(h=h, beta=BETA, noise_band=0.0015)
    second = MrftConfig(h=h * H2_RATIO, beta=BETA_SECOND, noise_band=0.0015)
    print(f'simulator z channel (hdi_detector.sim, sensor noise on: mocap 0.3 mm), the live pipeline in process '
          f'(relay on the vehicle), h {h} beta {BETA} 5 s + {H2_RATIO} h beta {BETA_SECOND} 5 s, {seeds} seeds:')
    table2 = {'qdrone': QDRONE, 'qdrone_payload': PAYLOAD}
    ident = {}
    for name in ('qdrone', 'qdrone_payload'):
        z = z_channel_linearisation(load_platform(name))
        lin = PlantParams(z.k_eq, z.t1_s, z.t_prop_s, z.tau_s)
        rows = []
        for s in range(seeds):
            t0 = time.perf_counter()
            recs = run_session_on_sim(name, first, second, 10.0, np.random.default_rng(s))
            t_sim = time.perf_counter() - t0
            r = identify(recs, model)
            if not r.success:
                print(f'  {name} seed {s}: FAILED {r.message}')
                continue
            rows.append(errs(r.params, lin))
            ident.setdefault(name, []).append(r.params)
            e = rows[-1]
            print(f'  {name:<15s} seed {s}: K {r.params.k_eq:.4f} T1 {r.params.t1_s:.4f} Tp {r.params.t_prop_s:.4f} '
                  f'tau {r.params.tau_s:.4f} | err K {e[0]:+.1%} T1 {e[1]:+.1%} Tp {e[2]:+.1%} tau {e[3]:+.1%} | '
                  f'residual {r.fit_residual * 1e3:.2f} mm | sim {t_sim:.1f} s, identify {r.compute_time_s:.2f} s')
        print(f'  {name}: linearisation K {lin.k_eq:.4f} T1 {lin.t1_s:.4f} Tp {lin.t_prop_s:.4f} tau {lin.tau_s:.4f} '
              f'(to the true height: the record is on capture stamps); Table 2 {table2[name]}')
        if rows:
            a = np.abs(np.array(rows))
            print(f'    max|err| K {a[:, 0].max():5.1%} T1 {a[:, 1].max():5.1%} Tp {a[:, 2].max():5.1%} '
                  f'tau {a[:, 3].max():5.1%}')
    if 'qdrone' in ident and 'qdrone_payload' in ident:
        g_true = g_flown(PAYLOAD, QDRONE)
        gs = [normalising_factor_g(PlatformParams(q.k_eq, *FLOWN, q.t1_s), PlatformParams(p.k_eq, *FLOWN, p.t1_s))
              for q, p in zip(ident['qdrone'], ident['qdrone_payload'])]
        print(f'  G (eq 23, flown gains, both platforms identified): {np.round(gs, 4).tolist()} vs Table 2 '
              f'{g_true:.4f}: max err {np.max(np.abs(np.array(gs) / g_true - 1)):.1%}')


def bench_dds(platforms: list[str], rtf: float, runs: int, relay: str) -> None:
    """The whole node graph over DDS on loopback (sim_node, estimator/feature/detector/gripper nodes, the
    recorder, sysid_node; use_sim_time), the payload_sysid_pull flight: sysid/start at 1.5 s, the result
    from the recorded bag, against the simulator's linearisation and Table 2's G."""
    import re
    import tempfile

    from hdi_detector.rosio.bag import read_bag
    from hdi_detector.testing.flight_actions import start_action
    from hdi_detector.sim import load_platform, z_channel_linearisation
    from hdi_detector.system.demo import run_flight

    domain = 60 + os.getpid() % 30
    print(f'node graph over DDS (domain {domain}), payload_sysid_pull, real_time_factor {rtf}, relay on the {relay}, '
          f'h 5, beta {BETA}, 10 s; load {os.getloadavg()[0]:.2f}')
    for name in platforms:
        z = z_channel_linearisation(load_platform(name))
        lin = PlantParams(z.k_eq, z.t1_s, z.t_prop_s, z.tau_s)
        g_true = g_flown(PAYLOAD if name == 'qdrone_payload' else QDRONE)
        rows, gerrs = [], []
        for i in range(runs):
            replies = []
            with tempfile.TemporaryDirectory() as d:
                t0 = time.monotonic()
                summary = run_flight(Path(d) / 'f', name, 'payload_sysid_pull', rtf, domain_id=domain, progress=False,
                                     extra_nodes=('sysid_node',), actions=[(t, start_action(replies)) for t in (1.5, 2.0, 2.5, 3.0)],
                                     overrides={'sysid_node': {'measurement': 'mocap', 'platform_kp': FLOWN[0],
                                                               'platform_kd': FLOWN[1],
                                                               'relay_on_vehicle': relay == 'vehicle'},
                                                'sim_node': {'seed': i}})
                wall = time.monotonic() - t0
                rtfs = re.findall(r'real-time factor ([0-9.]+)', (Path(d) / 'f' / 'logs' / 'sim_node.log').read_text())
                res = read_bag(summary['bag']).get('sysid/result')
                load = os.getloadavg()[0]
            msgs = res.messages if res is not None else []
            if not msgs:
                print(f'  {name} run {i}: no result ({[r.message for r in replies]})')
                rows.append(np.full(4, np.nan))
                continue
            r = msgs[-1]
            if not r.success:
                print(f'  {name} run {i}: FAILED {r.message} | achieved rtf {rtfs}, load {load:.2f}')
                rows.append(np.full(4, np.nan))
                continue
            e = errs(PlantParams(r.k_eq, r.t1_s, r.t_prop_s, r.tau_s), lin)
            rows.append(e)
            gerrs.append(r.normalisation_g / g_true - 1)
            delay = re.search(r'loop delay[^;]*', r.message)
            print(f'  {name} run {i}: K {r.k_eq:.4f} T1 {r.t1_s:.4f} Tp {r.t_prop_s:.4f} tau {r.tau_s:.4f} | err K '
                  f'{e[0]:+.1%} T1 {e[1]:+.1%} Tp {e[2]:+.1%} tau {e[3]:+.1%} | G {r.normalisation_g:.4f} '
                  f'({gerrs[-1]:+.1%}) | a0 {r.oscillation_amplitude_a0 * 100:.2f} cm w0 '
                  f'{r.oscillation_frequency_rad_s:.2f} rad/s {r.periods_used} periods | achieved rtf {rtfs}, '
                  f'{wall:.0f} s wall, load {load:.2f}{" | " + delay.group(0) if delay else ""}')
        a = np.abs(np.array(rows))
        ok = np.all(np.isfinite(a), axis=1)
        print(f'  {name}: converged {ok.sum()}/{len(rows)}; linearisation K {lin.k_eq:.4f} T1 {lin.t1_s:.4f} '
              f'Tp {lin.t_prop_s:.4f} tau {lin.tau_s:.4f} (to the true height; the record is on capture stamps); '
              f'G (flown gains) {g_true:.4f}')
        if ok.any():
            print(f'    max|err| K {a[ok, 0].max():.1%} T1 {a[ok, 1].max():.1%} Tp {a[ok, 2].max():.1%} '
                  f'tau {a[ok, 3].max():.1%} | G max {np.max(np.abs(gerrs)):.1%}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--plants', type=int, default=20)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--noise-mm', type=float, default=1.0)
    ap.add_argument('--sim-seeds', type=int, default=3)
    ap.add_argument('--sim-h', type=float, default=7.0)   # sysid_node's h
    ap.add_argument('--no-sim', action='store_true')
    ap.add_argument('--dds', action='store_true', help='only: the node graph with sysid_node over DDS')
    ap.add_argument('--rtf', type=float, default=1.0, help='sim_node real_time_factor for --dds')
    ap.add_argument('--runs', type=int, default=3, help='flights per platform for --dds')
    ap.add_argument('--relay', choices=('vehicle', 'node'), default='vehicle', help='where the relay runs (--dds)')
    ap.add_argument('--platforms', nargs='+', default=['qdrone_payload', 'qdrone'], help='for --dds')
    a = ap.parse_args()
    if a.dds:
        bench_dds(a.platforms, a.rtf, a.runs, a.relay)
        return
    import torch
    torch.set_num_threads(1)
    model = DnnMrftModel.load()
    print(f'model: space {model.space.as_dict()}, beta {model.beta}, {model.space.n_classes} classes')
    bench_linear(model, a.plants, a.seed, a.noise_mm * 1e-3)
    if not a.no_sim:
        bench_sim(model, a.sim_seeds, a.sim_h)


if __name__ == '__main__':
    main()
