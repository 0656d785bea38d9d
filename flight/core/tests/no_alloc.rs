//! Zero heap allocations per controller update, asserted (the README's claim): a counting
//! global allocator wraps the system one for this test binary, and closed-loop runs of the
//! MPC (default settings, both field models, a recovery forced; f64 and f32, difference and
//! analytic Jacobians) and B-dot on the test plant
//! must not allocate between the first and the last update.

mod common;
mod counting_alloc;

use common::*;
use counting_alloc::allocs;
use flight_core::bdot::Bdot;
use flight_core::mpc::{FieldModel, Jacobian, MpcSettings, PaperMpc, PaperMpcF32};
use flight_core::Controller;

/// Allocations made by 5 minutes (3000 updates) of `c` in closed loop (the test plant is
/// stack-only too).
fn allocations(c: &mut dyn Controller) -> (u64, u64) {
    let mut updates = 0;
    let a0 = allocs();
    run_closed_loop(c, 5.0, |_| updates += 1);
    (allocs() - a0, updates)
}

#[test]
fn controller_updates_never_allocate() {
    // The count must move when something allocates (so the assertions below can fail).
    let before = allocs();
    let v: Vec<u8> = Vec::with_capacity(16);
    drop(v);
    assert!(allocs() > before, "the counting allocator counts");

    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let mut c = PaperMpc::new(MpcSettings {
            field_model: fm,
            ..MpcSettings::default()
        });
        let (a, n) = allocations(&mut c);
        assert_eq!(a, 0, "MPC {fm:?}: {a} allocations in {n} updates");
    }
    // The old default regime (Tf 25 s, N 10, R2 1e-5) goes through recoveries: they must not
    // allocate either.
    let mut c = PaperMpc::new(MpcSettings {
        tf_s: 25.0,
        n: 10,
        r2: 1e-5,
        field_model: FieldModel::Hold,
        ..MpcSettings::default()
    });
    let (a, n) = allocations(&mut c);
    assert_eq!(a, 0, "MPC with recoveries: {a} allocations in {n} updates");
    assert!(
        c.recovery_count() > 0,
        "this regime recovers (else the case tests nothing new)"
    );
    // Analytic Jacobians (tangent sweeps, trajectory on the stack), in f64 and in f32, the
    // latter also through recoveries.
    for fm in [FieldModel::Hold, FieldModel::Predict] {
        let s = MpcSettings {
            field_model: fm,
            jacobian: Jacobian::Analytic,
            ..MpcSettings::default()
        };
        let (a, n) = allocations(&mut PaperMpc::new(s));
        assert_eq!(
            a, 0,
            "MPC f64 analytic {fm:?}: {a} allocations in {n} updates"
        );
        let (a, n) = allocations(&mut PaperMpcF32::new(s));
        assert_eq!(a, 0, "MPC f32 {fm:?}: {a} allocations in {n} updates");
    }
    let mut c = PaperMpcF32::new(MpcSettings {
        tf_s: 25.0,
        n: 10,
        r2: 1e-5,
        field_model: FieldModel::Hold,
        jacobian: Jacobian::Analytic,
        ..MpcSettings::default()
    });
    let (a, n) = allocations(&mut c);
    assert_eq!(
        a, 0,
        "MPC f32 with recoveries: {a} allocations in {n} updates"
    );
    assert!(c.recovery_count() > 0, "this regime recovers in f32 too");
    let mut b = Bdot::default();
    let (a, n) = allocations(&mut b);
    assert_eq!(a, 0, "B-dot: {a} allocations in {n} updates");
}
