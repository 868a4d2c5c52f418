"""The paper's Fig 8 on the simulator: the same pull on qdrone and qdrone_payload, z error scaled by G.

    nice .venv/bin/python tools/normalisation_demo.py [--out fig8.png] [--seed 0]

1. Identify both platforms' z channels with MRFT + DNN-MRFT on the simulator (10 s each).
2. Fly the same pull (4 N down, 1.4 s, 0.2 s ramps) on both; z error = setpoint - mocap z.
3. Compare e_T (trained platform, qdrone) with s * e_P (payload) for several scalings s:
   1 (none), G of eq 23 with the flown PD gains, G of eq 23 with MRFT-tuned gains, G x m_P / m_T
   (eq 23 corrected by the mass ratio: see ``mass_corrected_g``) and the least-squares best s
   (an upper bound of what any scalar can do). Figure of merit: normalised RMS difference
   rms(e_T - s e_P) / rms(e_T) over the pull and 2 s after it.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Run from a checkout (``python tools/normalisation_demo.py``): the package beside this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hdi_detector.sysid.identify import IdentificationResult, identify
from hdi_detector.sysid.mrft import MrftConfig
from hdi_detector.sysid.tuning import PlatformParams, normalising_factor_g

PULL = {'type': 'pull', 't_s': 2.0, 'duration_s': 1.4, 'ramp_s': 0.2, 'magnitude_n': 4.0}
WINDOW_S = (1.8, 5.4)


def mass_corrected_g(g_eq23: float, trained_mass_kg: float, platform_mass_kg: float) -> float:
    """Eq 23 times m_P / m_T.

    Why: under PD control of eq 10, a force F gives the steady error F T1 / (m K_eq K_P), and
    K_eq / T1 = (thrust per command) / m, so the error depends on K_P and the thrust per command,
    c = m K_eq / T1, not on K_eq / T1 alone. Eq 23 (with K_d equal on both platforms) scales by the
    ratio of K_eq / T1, i.e. by c / m; multiplying by the mass ratio turns it into the ratio of c K_P.
    """
    return g_eq23 * platform_mass_kg / trained_mass_kg


def steady_state_g(trained: PlatformParams, platform: PlatformParams, trained_mass_kg: float,
                   platform_mass_kg: float) -> float:
    """(K_P c)_P / (K_P c)_T with c = m K_eq / T1 the thrust per unit command: the ratio of steady pull errors
    (``tuning.force_equivalent_g`` with the masses given here)."""
    from dataclasses import replace

    from hdi_detector.sysid.tuning import force_equivalent_g
    return force_equivalent_g(replace(trained, mass_kg=trained_mass_kg), replace(platform, mass_kg=platform_mass_kg))


@dataclass
class DemoResult:
    """Everything the figure and the report need."""

    t_s: np.ndarray
    e_trained: np.ndarray
    e_payload: np.ndarray
    scales: dict[str, float]
    nrms: dict[str, float]
    ident: dict[str, IdentificationResult]


def _pull_error(platform: str, seed: int, sensor_noise: bool, pd: tuple[float, float] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Fly the pull; ``pd`` = (kp_z, kd_z) replaces the profile's altitude PD gains (integral kept)."""
    from dataclasses import replace

    from hdi_detector.sim import Event, Scenario, Simulator, Waypoint, load_platform

    plat = load_platform(platform)
    if pd is not None:
        plat = replace(plat, controller=replace(plat.controller, kp_z=float(pd[0]), kd_z=float(pd[1])))
    sc = Scenario(duration_s=6.0, name='fig8_pull', platform=platform,
                  setpoints=(Waypoint(0.0, (0.0, 0.0, 1.0), 0.0),), events=(Event(**PULL),), sensor_noise=sensor_noise)
    sim = Simulator(plat, sc, np.random.default_rng(seed))
    sim.run()
    log = sim.flight_log(seed=seed)
    t = log.mocap.stamp_s
    sp = np.interp(t, log.setpoint.stamp_s, log.setpoint.position_m[:, 2])
    return t, sp - log.mocap.position_m[:, 2]


def run_demo(seed: int = 0, sensor_noise: bool = False, h: float = 5.0, beta: float = -0.5,
             fly_tuned: bool = False) -> DemoResult:
    """Identify both platforms, fly the pull on both, compute scalings and normalised RMS differences.

    fly_tuned: each platform flies the pull with its own MRFT-tuned PD gains (the paper's setting,
    where DNN-MRFT also tunes the controller) instead of the profile's gains.
    """
    from hdi_detector.sim import load_platform
    from hdi_detector.sim.mrft_flight import run_mrft_on_sim
    from hdi_detector.sysid.dnn_mrft import DnnMrftModel

    model = DnnMrftModel.load()
    ident, params = {}, {}
    for name in ('qdrone', 'qdrone_payload'):
        rec = run_mrft_on_sim(name, MrftConfig(h=h, beta=beta, noise_band=0.0015), 10.0, np.random.default_rng(seed))
        r = identify([rec], model)
        if not r.success:
            raise RuntimeError(f'identification of {name} failed: {r.message}')
        ident[name] = r
        gains = load_platform(name).controller
        params[name] = (PlatformParams(r.params.k_eq, gains.kp_z, gains.kd_z, r.params.t1_s),
                        PlatformParams(r.params.k_eq, r.pd.kp, r.pd.kd, r.params.t1_s))
    pd = {n: ((ident[n].pd.kp, ident[n].pd.kd) if fly_tuned else None) for n in ident}
    t, e_t = _pull_error('qdrone', seed, sensor_noise, pd['qdrone'])
    t_p, e_p = _pull_error('qdrone_payload', seed, sensor_noise, pd['qdrone_payload'])
    e_p = np.interp(t, t_p, e_p)
    g_flown = normalising_factor_g(params['qdrone'][0 if not fly_tuned else 1],
                                   params['qdrone_payload'][0 if not fly_tuned else 1])
    g_tuned = normalising_factor_g(params['qdrone'][1], params['qdrone_payload'][1])
    m_t = load_platform('qdrone').total_mass_kg
    m_p = load_platform('qdrone_payload').total_mass_kg
    sel = (t >= WINDOW_S[0]) & (t <= WINDOW_S[1])
    s_opt = float(np.dot(e_t[sel], e_p[sel]) / np.dot(e_p[sel], e_p[sel]))
    fl_t, fl_p = params['qdrone'][1 if fly_tuned else 0], params['qdrone_payload'][1 if fly_tuned else 0]
    g_ss = steady_state_g(fl_t, fl_p, m_t, m_p)
    scales = {'none': 1.0, 'G eq23 (gains flown)': g_flown, 'G eq23 (MRFT-tuned gains)': g_tuned,
              'G eq23 (gains flown) x m_P/m_T': mass_corrected_g(g_flown, m_t, m_p),
              'steady-state K_P c ratio (no K_d)': g_ss, 'best scalar (least squares)': s_opt}
    rms_t = float(np.sqrt(np.mean(e_t[sel] ** 2)))
    nrms = {k: float(np.sqrt(np.mean((e_t[sel] - s * e_p[sel]) ** 2)) / rms_t) for k, s in scales.items()}
    return DemoResult(t[sel], e_t[sel], e_p[sel], scales, nrms, ident)


def plot(res: DemoResult, out: Path, title: str = 'Same 4 N pull on both platforms, z error normalised by G '
         '(paper Fig 8)') -> None:
    """Fig 8 style: trained platform, payload platform, payload scaled (eq 23 and the mass-corrected one)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.plot(res.t_s, res.e_trained * 100, label='qdrone (trained platform)', color='tab:blue')
    ax.plot(res.t_s, res.e_payload * 100, label=f'qdrone_payload, unscaled (nRMS {res.nrms["none"]:.2f})',
            color='tab:orange')
    for key, col in (('G eq23 (gains flown)', 'gold'), ('steady-state K_P c ratio (no K_d)', 'tab:green'),
                     ('best scalar (least squares)', 'tab:gray')):
        ax.plot(res.t_s, res.scales[key] * res.e_payload * 100, '--', color=col,
                label=f'payload x {key} = {res.scales[key]:.3f} (nRMS {res.nrms[key]:.2f})')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('z error (setpoint - mocap) [cm]')
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    """CLI (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=Path('fig8_normalisation.png'))
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--sensor-noise', action='store_true', help='noisy pull flights (identification is always noisy)')
    ap.add_argument('--fly-tuned', action='store_true', help='each platform flies its MRFT-tuned PD gains')
    a = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    res = run_demo(a.seed, a.sensor_noise, fly_tuned=a.fly_tuned)
    for name, r in res.ident.items():
        p = r.params
        print(f'{name}: K_eq {p.k_eq:.4f} T1 {p.t1_s:.4f} T_prop {p.t_prop_s:.4f} tau {p.tau_s:.4f}; '
              f'MRFT-tuned Kp {r.pd.kp:.2f} Kd {r.pd.kd:.2f}')
    print(f'peak z error: qdrone {res.e_trained.max() * 100:.2f} cm, qdrone_payload {res.e_payload.max() * 100:.2f} cm')
    for k, s in res.scales.items():
        print(f'  scale {k:<36s} {s:7.4f} -> normalised RMS difference {res.nrms[k]:.3f}')
    plot(res, a.out, 'Same 4 N pull, ' + ('each platform on its MRFT-tuned PD' if a.fly_tuned else
                                          'profile PD gains (40, 18) on both') + ' (paper Fig 8)')
    print(f'wrote {a.out}')


if __name__ == '__main__':
    main()
