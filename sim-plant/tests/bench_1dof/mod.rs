//! The 1-DOF bilateral bench of `schemes_1dof.rs`: masses, hand, wall,
//! the scheme laws and the impaired link.

use nalgebra::Vector1;
use teleop_control::scheme::csm::{CsmPacket, CsmReceiver, CsmSender};
use teleop_control::scheme::filter::FilteredDerivative;
use teleop_control::scheme::kfb::{reflect, KfbSlave};
use teleop_control::scheme::model_mediated::{
    render, ContactEstimator, EstimatorSettings, JointContact,
};
use teleop_control::scheme::passivity::{PassivityLimits, PassivityObserver};
use teleop_control::scheme::peb::{PdCoupling, PebForm, VelocityPi};
use teleop_control::scheme::wave::{WaveMaster, WaveSlave, WaveTransform};
use teleop_control::scheme::wave_integral::{EnergyConservingFilter, WaveIntegral, WaveIntegrator};
use teleop_sim::impairment::{Fate, Impairment, ImpairmentParams};

type V = Vector1<f64>;
const DT: f64 = 1e-3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    Peb,
    Kfb,
    Wave,
    WaveIntegral,
    Csm,
    ModelMediated,
}

/// What crosses the link in either direction (a superset; each scheme uses its part).
#[derive(Clone, Copy)]
struct Msg {
    x: f64,
    v: f64,
    force: f64,
    wave: f64,
    energy_in: f64,
    integral: WaveIntegral<1>,
    csm: CsmPacket<1>,
    contact: JointContact,
}

impl Default for Msg {
    fn default() -> Self {
        Self {
            x: 0.0,
            v: 0.0,
            force: 0.0,
            wave: 0.0,
            energy_in: 0.0,
            integral: WaveIntegral::zero(),
            csm: CsmPacket {
                sum: V::zeros(),
                index: 0,
            },
            contact: JointContact::default(),
        }
    }
}

/// One direction: the impairment model, and the packets in flight.
struct Link {
    model: Impairment,
    in_flight: Vec<(f64, Msg)>,
    /// The newest message that has arrived (what a latest-value receiver holds).
    held: Msg,
}

impl Link {
    fn new(delay_ms: usize, loss: f64, seed: u64) -> Self {
        let params = ImpairmentParams {
            delay: delay_ms as f64 * 1e-3,
            loss,
            ..ImpairmentParams::NONE
        };
        Self {
            model: Impairment::new(params, seed).unwrap(),
            in_flight: Vec::new(),
            held: Msg::default(),
        }
    }

    fn send(&mut self, t: f64, m: Msg) {
        if let Fate::Delivered(arrivals) = self.model.send(t, 64) {
            for a in arrivals.into_iter().flatten() {
                self.in_flight.push((a, m));
            }
        }
    }

    /// The packets that have arrived by `t`, in arrival order.
    fn arrived(&mut self, t: f64) -> Vec<Msg> {
        self.in_flight.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n = self
            .in_flight
            .iter()
            .take_while(|(a, _)| *a <= t + 1e-9)
            .count();
        let got: Vec<Msg> = self.in_flight.drain(..n).map(|(_, m)| m).collect();
        if let Some(last) = got.last() {
            self.held = *last;
        }
        got
    }
}

pub struct Outcome {
    /// Largest |x_s| (m).
    pub max_slave: f64,
    /// Peak-to-peak of the contact force over the last second (N).
    pub force_swing: f64,
    /// Lowest energy the two sides' split passivity observers saw (J).
    pub lowest_observed: f64,
    /// Lowest total energy the channel (laws and link) ever held,
    /// `−Σ (τ_m v_m + τ_s v_s) dt` from both sides' full histories (J).
    pub energy_min: f64,
    /// RMS of the force the operator feels minus the force the environment
    /// applies, over the ticks where either is non-zero (N).
    pub force_rmse: f64,
    pub finite: bool,
}

/// Run 6 s: the hand moves the master to 0.35 m in 1 s and holds it there;
/// the wall is at 0.3 m with stiffness `wall` (N/m).
pub fn run(scheme: Scheme, wall: f64, delay_ms: usize) -> Outcome {
    run_lossy(scheme, wall, delay_ms, 0.0)
}

/// As [`run`], with a fraction `loss` of the packets lost each way.
pub fn run_lossy(scheme: Scheme, wall: f64, delay_ms: usize, loss: f64) -> Outcome {
    let (mm, bm, ms, bs) = (0.5, 2.0, 2.0, 5.0);
    let (kh, bh) = (300.0, 20.0);
    let coupling = PdCoupling {
        kp: V::new(2000.0),
        kd: V::new(60.0),
    };
    let mut kfb = KfbSlave::new(V::new(2000.0), V::new(60.0), V::new(0.002));
    let b = 60.0;
    let t = WaveTransform::impedance(&V::new(b)).unwrap();
    let mut wm = WaveMaster::new(t, V::new(200.0));
    let mut ws = WaveSlave::new(t, V::new(200.0));
    let mut pi = VelocityPi::new(V::new(2000.0), V::new(60.0), PebForm::VelocityPi);
    let mut dm = FilteredDerivative::new(V::new(0.002));
    let mut ds = FilteredDerivative::new(V::new(0.002));
    let limits = PassivityLimits {
        tolerance: 1e-9,
        max_streak: 0,
    };
    let mut po_m = PassivityObserver::new(limits);
    let mut po_s = PassivityObserver::new(limits);
    let (mut xm, mut vm, mut xs, mut vs) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut down = Link::new(delay_ms, loss, 11);
    let mut up = Link::new(delay_ms, loss, 12);
    let (mut int_m, mut int_s) = (
        WaveIntegrator::<1>::default(),
        WaveIntegrator::<1>::default(),
    );
    let (mut ecf_m, mut ecf_s) = (
        EnergyConservingFilter::<1>::new(0.005, DT),
        EnergyConservingFilter::<1>::new(0.005, DT),
    );
    let (mut csm_tx_m, mut csm_tx_s) = (CsmSender::<1>::new(DT), CsmSender::<1>::new(DT));
    let settings = EstimatorSettings {
        threshold: 0.5,
        forgetting: 0.995,
        max_stiffness: 2000.0,
        max_stiffness_rate: 1e5,
        min_samples: 20,
    };
    let mut estimator = ContactEstimator::<1>::new(settings);
    let (mut err2, mut err_n) = (0.0f64, 0u32);
    let (mut csm_rx_m, mut csm_rx_s) =
        (CsmReceiver::<1, 64>::new(DT), CsmReceiver::<1, 64>::new(DT));
    let (mut max_slave, mut fmin, mut fmax) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    let (mut energy, mut energy_min) = (0.0f64, 0.0f64);
    let ticks = 6000;
    for k in 0..ticks {
        let time = k as f64 * DT;
        let target = 0.35 * (time / 1.0).min(1.0);
        let f_hand = kh * (target - xm) - bh * vm;
        let f_env = if xs > 0.3 {
            (wall * (xs - 0.3) + 10.0 * vs).max(0.0)
        } else {
            0.0
        };
        let vm_f = dm.step(&V::new(xm), DT)[0];
        let vs_f = ds.step(&V::new(xs), DT)[0];
        // What has arrived by this tick; the lossy-network variants take
        // every packet, the others the newest (held across losses).
        for m in down.arrived(time) {
            ecf_s.receive(&m.integral, m.csm.index);
            csm_rx_s.receive(&m.csm);
        }
        for m in up.arrived(time) {
            ecf_m.receive(&m.integral, m.csm.index);
            csm_rx_m.receive(&m.csm);
        }
        let (from_master, from_slave) = (down.held, up.held);
        po_m.receive(from_slave.energy_in);
        po_s.receive(from_master.energy_in);
        let (tau_m, tau_s, to_slave, to_master) = match scheme {
            Scheme::Peb => {
                let ts = coupling.torque(
                    (&V::new(xs), &V::new(vs_f)),
                    (&V::new(from_master.x), &V::new(from_master.v)),
                )[0];
                let tm = coupling.torque(
                    (&V::new(xm), &V::new(vm_f)),
                    (&V::new(from_slave.x), &V::new(from_slave.v)),
                )[0];
                (
                    tm,
                    ts,
                    Msg {
                        x: xm,
                        v: vm_f,
                        ..Msg::default()
                    },
                    Msg {
                        x: xs,
                        v: vs_f,
                        ..Msg::default()
                    },
                )
            }
            Scheme::Kfb => {
                let ts = kfb.step(&V::new(from_master.x), &V::new(xs), DT)[0];
                let tm = reflect(&V::new(1.0), &V::new(from_slave.force))[0];
                (
                    tm,
                    ts,
                    Msg {
                        x: xm,
                        ..Msg::default()
                    },
                    Msg {
                        force: f_env,
                        ..Msg::default()
                    },
                )
            }
            Scheme::ModelMediated => {
                let ts = kfb.step(&V::new(from_master.x), &V::new(xs), DT)[0];
                let model = estimator.step(&V::new(xs), &V::new(f_env), DT)[0];
                let tm = render(&[from_slave.contact], &V::new(xm), settings.max_stiffness)[0];
                (
                    tm,
                    ts,
                    Msg {
                        x: xm,
                        ..Msg::default()
                    },
                    Msg {
                        contact: model,
                        ..Msg::default()
                    },
                )
            }
            Scheme::Wave => {
                let mo = wm.step(&V::new(vm_f), &V::new(from_slave.wave), DT);
                let (gain, offset) = pi.affine(&V::new(vs_f), DT);
                let so = ws.step_affine(&gain, &offset, &V::new(from_master.wave), DT);
                pi.commit(&so.velocity, &V::new(vs_f), DT);
                (
                    -mo.force[0],
                    so.force[0],
                    Msg {
                        wave: mo.wave[0],
                        ..Msg::default()
                    },
                    Msg {
                        wave: so.wave[0],
                        ..Msg::default()
                    },
                )
            }
            Scheme::WaveIntegral | Scheme::Csm => {
                let (v_m, v_s) = if scheme == Scheme::Csm {
                    (csm_rx_m.step(DT), csm_rx_s.step(DT))
                } else {
                    (ecf_m.step(DT), ecf_s.step(DT))
                };
                let mo = wm.step(&V::new(vm_f), &v_m, DT);
                let (gain, offset) = pi.affine(&V::new(vs_f), DT);
                let so = ws.step_affine(&gain, &offset, &v_s, DT);
                pi.commit(&so.velocity, &V::new(vs_f), DT);
                let to_slave = Msg {
                    integral: int_m.step(&mo.wave, DT),
                    csm: csm_tx_m.step(&mo.wave, DT),
                    ..Msg::default()
                };
                let to_master = Msg {
                    integral: int_s.step(&so.wave, DT),
                    csm: csm_tx_s.step(&so.wave, DT),
                    ..Msg::default()
                };
                (-mo.force[0], so.force[0], to_slave, to_master)
            }
        };
        // Passivity observers on the torques each side's scheme applies.
        po_m.observe(tau_m * vm_f, DT);
        po_s.observe(tau_s * vs_f, DT);
        energy -= (tau_m * vm_f + tau_s * vs_f) * DT;
        energy_min = energy_min.min(energy);
        let to_slave = Msg {
            energy_in: po_m.local().input,
            ..to_slave
        };
        let to_master = Msg {
            energy_in: po_s.local().input,
            ..to_master
        };
        // Sent now, at the earliest received next tick.
        down.send(time + DT, to_slave);
        up.send(time + DT, to_master);
        // The two masses, semi-implicit Euler in 10 substeps.
        for _ in 0..10 {
            let h = DT / 10.0;
            let f_env = if xs > 0.3 {
                (wall * (xs - 0.3) + 10.0 * vs).max(0.0)
            } else {
                0.0
            };
            vm += (f_hand + tau_m - bm * vm) / mm * h;
            xm += vm * h;
            vs += (tau_s - bs * vs - f_env) / ms * h;
            xs += vs * h;
        }
        if !(xs.is_finite() && xm.is_finite()) || xs.abs() > 100.0 {
            return Outcome {
                max_slave: f64::INFINITY,
                force_swing: f64::INFINITY,
                lowest_observed: po_m.lowest(),
                energy_min,
                force_rmse: f64::INFINITY,
                finite: false,
            };
        }
        max_slave = max_slave.max(xs.abs());
        if tau_m != 0.0 || f_env != 0.0 {
            err2 += (-tau_m - f_env).powi(2);
            err_n += 1;
        }
        if k >= ticks - 1000 {
            fmin = fmin.min(f_env);
            fmax = fmax.max(f_env);
        }
    }
    Outcome {
        max_slave,
        force_swing: fmax - fmin,
        lowest_observed: po_m.lowest().min(po_s.lowest()),
        energy_min,
        force_rmse: (err2 / f64::from(err_n.max(1))).sqrt(),
        finite: true,
    }
}

pub fn describe(s: Scheme, wall: f64, d: usize) -> String {
    describe_lossy(s, wall, d, 0.0)
}

pub fn describe_lossy(s: Scheme, wall: f64, d: usize, loss: f64) -> String {
    let o = run_lossy(s, wall, d, loss);
    format!("{s:?} wall {wall} N/m delay {d} ms loss {loss}: max |x_s| {:.3} m, force swing {:.2} N, split observers' lowest {:.3} J, channel energy min {:.3} J, force RMSE {:.2} N, finite {}", o.max_slave, o.force_swing, o.lowest_observed, o.energy_min, o.force_rmse, o.finite)
}
