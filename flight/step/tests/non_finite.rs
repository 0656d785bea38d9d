//! The core measures the health of the law's output: whatever non-finite value (NaN, +inf,
//! -inf) a controller puts into any of its reals (m_x, v, ||F||) at whichever steps, those
//! steps and only those command 0 in safe mode with fault bit 2 and the trigger `non_finite`,
//! every answer can be sent (nothing non-finite reaches a frame), and the node is back to
//! normal at the next good step.
use flight_core::mpc::RecoveryReason;
use flight_core::{Controller, Measurement, Output};
use flight_step::{Clock, ComputeTime, DeclareSettings, StepAnswer, StepCore, StepSettings};
use proptest::prelude::*;
use protocol::{fault, CanFrame, ControllerKind, FlightMode, Gyro, Mag, Message, Sync};

/// No compute times here.
struct NoClock;
impl Clock for NoClock {
    type Stamp = ();
    fn now(&self) {}
    fn seconds(&self, _: (), _: ()) -> f64 {
        0.0
    }
}

/// A good MPC-like output (1 A m^2 in condition 1), but at step k with `bad[k] = Some((field,
/// x))` the value x in field 0 (m_x), 1 (v) or 2 (||F||).
struct Scripted {
    k: usize,
    bad: Vec<Option<(usize, f64)>>,
}

impl Controller for Scripted {
    fn update(&mut self, _: &Measurement) -> Output {
        let mut o = Output {
            m_x_am2: 1.0,
            v: 2.0,
            f_norm: 0.25,
            phase: 1,
            gmres_iterations: 10,
            residual_evals: 13,
            ..Output::ZERO
        };
        if let Some(Some((field, x))) = self.bad.get(self.k) {
            *[&mut o.m_x_am2, &mut o.v, &mut o.f_norm][*field] = *x;
        }
        self.k += 1;
        o
    }
    fn reset(&mut self) {
        self.k = 0;
    }
}

fn frame(m: Message, counter: u8) -> CanFrame {
    protocol::encode(&m, counter).unwrap()
}

/// Runs `steps` complete steps (Sync, Gyro, Mag) through a core over `c`; the answers.
fn run(c: Scripted, steps: u16) -> Vec<StepAnswer<()>> {
    let settings = StepSettings {
        law: ControllerKind::Mpc,
        max_sample_age_s: 0.25,
        schedule: None,
        m_max_am2: 10.0,
        compute_time: ComputeTime::Off,
        declare: DeclareSettings::default(),
    };
    let mut core = StepCore::new(settings, c);
    let mut answers = vec![];
    for tick in 0..steps {
        let counter = (tick & 0x0F) as u8;
        let sync = Sync {
            tick,
            time_s: 0.1 * tick as f64,
            gyro_follows: true,
            mag_follows: true,
            last: false,
        };
        let gyro = Gyro {
            rate_rad_s: [0.1, 0.05, -0.05],
            saturated: [false; 3],
            fresh: true,
        };
        let mag = Mag {
            field_t: [2e-5, -1e-5 + 1e-7 * tick as f64, 3e-5],
            saturated: [false; 3],
            fresh: true,
        };
        for m in [Message::Sync(sync), Message::Gyro(gyro), Message::Mag(mag)] {
            core.on_frame(&frame(m, counter), &NoClock, |a| answers.push(a));
        }
    }
    answers
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

proptest! {
    #[test]
    fn non_finite_outputs_are_counted_safe_steps(
        bad in prop::collection::vec(
            prop::option::weighted(0.3, (0usize..3, non_finite())),
            1..40,
        )
    ) {
        let steps = bad.len() as u16;
        let answers = run(Scripted { k: 0, bad: bad.clone() }, steps);
        prop_assert_eq!(answers.len(), bad.len());
        let mut safe = false;
        for (k, (a, b)) in answers.iter().zip(&bad).enumerate() {
            // Every message encodes: no NaN or inf left in a frame.
            for (m, c) in a.messages() {
                prop_assert!(protocol::encode::<CanFrame>(m, *c).is_ok(), "step {}: {:?}", k, m);
            }
            let cmd = a.messages().find_map(|(m, _)| match m {
                Message::DipoleCommand(d) => Some(*d),
                _ => None,
            });
            let cmd = cmd.expect("a DipoleCommand in every answer");
            let o = a.output;
            prop_assert!(o.m_x_am2.is_finite() && o.v.is_finite() && o.f_norm.is_finite());
            if b.is_some() {
                prop_assert!(a.non_finite && !a.refused, "step {}", k);
                prop_assert_eq!(a.mode, FlightMode::Safe);
                prop_assert_eq!((a.m_x_am2, cmd.m_x_am2, cmd.enable), (0.0, 0.0, false));
                prop_assert_ne!(a.faults & fault::SENSOR_INVALID, 0);
                prop_assert_eq!(o.trigger, RecoveryReason::NonFinite.code());
                prop_assert_eq!(a.safe_change, (!safe).then_some(true));
                safe = true;
            } else {
                prop_assert!(!a.non_finite, "step {}", k);
                prop_assert_eq!(a.mode, FlightMode::MpcCondition1);
                prop_assert_eq!((a.m_x_am2, cmd.m_x_am2, cmd.enable), (1.0, 1.0, true));
                prop_assert_eq!(a.faults & fault::SENSOR_INVALID, 0);
                prop_assert_eq!(o.trigger, 0);
                prop_assert_eq!((o.v, o.f_norm), (2.0, 0.25));
                prop_assert_eq!(a.safe_change, safe.then_some(false));
                safe = false;
            }
        }
        let counted = answers.iter().filter(|a| a.non_finite).count();
        prop_assert_eq!(counted, bad.iter().flatten().count());
    }
}
