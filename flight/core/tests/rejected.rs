//! `Output::rejected`: both controllers flag a sample they refuse (screened out, or time not
//! advancing), and never the priming first sample, so the bus glue can tell "no command" from
//! "the law says 0".

use flight_core::bdot::Bdot;
use flight_core::mpc::PaperMpc;
use flight_core::{Controller, Measurement};

const W: [f64; 3] = [0.1, -0.05, 0.02];
const B: [f64; 3] = [2e-5, -1e-5, 3e-5];

fn m(t_s: f64) -> Measurement {
    Measurement {
        t_s,
        omega_rad_s: W,
        b_body_t: B,
    }
}

fn check(c: &mut dyn Controller) {
    let primed = c.update(&m(0.0));
    assert!(!primed.rejected, "priming is not a rejection: {primed:?}");
    let good = c.update(&m(0.1));
    assert!(!good.rejected, "{good:?}");
    for (what, x) in [
        ("same time", m(0.1)),
        ("time going backwards", m(0.05)),
        ("time NaN", m(f64::NAN)),
        (
            "rate NaN",
            Measurement {
                omega_rad_s: [f64::NAN; 3],
                ..m(0.2)
            },
        ),
        (
            "field absurd",
            Measurement {
                b_body_t: [5.0, 0.0, 0.0],
                ..m(0.2)
            },
        ),
    ] {
        let o = c.update(&x);
        assert!(o.rejected && o.m_x_am2 == 0.0, "{what}: {o:?}");
    }
    assert!(
        !c.update(&m(0.2)).rejected,
        "a good sample after rejections"
    );
    // After a reset (a plant restart: time back to 0) the first sample primes again.
    c.reset();
    assert!(!c.update(&m(0.0)).rejected);
    assert!(!c.update(&m(0.1)).rejected);
}

#[test]
fn bdot_flags_rejected_samples_only() {
    check(&mut Bdot::default());
    // A long gap restarts the estimator from the new sample: priming, not a rejection.
    let mut c = Bdot::default();
    c.update(&m(0.0));
    assert!(!c.update(&m(100.0)).rejected);
}

#[test]
fn mpc_flags_rejected_samples_only() {
    check(&mut PaperMpc::default());
}
