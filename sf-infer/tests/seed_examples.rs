//! The seed's hand-computed numbers, through blobs and the fixed-point kernels.
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used)]

use sf_infer::quantize::{frac_bits_for, from_fixed, to_fixed_i16};
use sf_infer::writer::{write_tabular, TabularSpec};
use sf_infer::{Input, Model, Scratch};

/// The documented tabular bound: `Σ_k |w̃_k|·2^-(fψ+1) + |ψ_k|·2^-(fw+1)`.
fn tabular_bound(psi: &[f64], w_fixed: &[i16], fp: u8, fw: u8) -> f64 {
    psi.iter()
        .zip(w_fixed)
        .map(|(p, &w)| {
            from_fixed(w.into(), fw).abs() * 2f64.powi(-(fp as i32) - 1)
                + p.abs() * 2f64.powi(-(fw as i32) - 1)
        })
        .sum()
}

/// ψ(s1,a1) = [1, .73, .9, 0, 0, 1.47], w = [2,1,5,0,0,3] ⇒ Q = 11.64 (the seed's one-hot example).
#[test]
fn seed_one_hot_example_gives_11_64() {
    let psi = [1.0, 0.73, 0.9, 0.0, 0.0, 1.47];
    let w = [2.0, 1.0, 5.0, 0.0, 0.0, 3.0];
    let (fp, fw) = (frac_bits_for(1.47), frac_bits_for(5.0));
    assert_eq!((fp, fw), (14, 12));
    // One policy, the seed's 3 states × 2 actions, one-hot features over (s, a): d = 6.
    // Only ψ(s1, a1) is the seed's; the other rows are zero.
    let mut table = vec![0i16; 3 * 2 * 6];
    for (k, &p) in psi.iter().enumerate() {
        table[k] = to_fixed_i16(p, fp).unwrap();
    }
    let spec = TabularSpec {
        policies: 1,
        states: 3,
        actions: 2,
        features: 6,
        psi_frac_bits: fp,
        w_frac_bits: fw,
        psi: table,
    };
    let blob = write_tabular(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, fw).unwrap()).collect();
    let task = model.task(&w_fixed).unwrap();
    let mut q = [0i64; 2];
    model.q_values(0, Input::State(0), &task, &mut Scratch::<0>::new(), &mut q).unwrap();
    let got = from_fixed(q[0], model.q_frac_bits());
    let bound = tabular_bound(&psi, &w_fixed, fp, fw);
    assert!((got - 11.64).abs() <= bound, "Q = {got}, bound {bound}");
    assert!(bound < 1e-3, "the bound itself is tight: {bound}");
}

/// Two policies, three actions, two features. Policy 1 was optimal for w1 = [1, 0] and picks
/// a0; policy 2 was optimal for w2 = [0, 1] and picks a2. On the new task w = [1, 1]:
///
/// ```text
///            a0            a1             a2
/// ψ_1     [1.0, 0.0]    [0.6, 0.6]     [0.0, 0.9]   Q_1 = 1.0  1.2  0.9
/// ψ_2     [0.9, 0.0]    [0.5, 0.5]     [0.0, 1.0]   Q_2 = 0.9  1.0  1.0
/// max_j                                               = 1.0  1.2  1.0  → a1, by policy 1
/// ```
/// GPI picks a1, which neither source policy picks on its own task.
#[test]
fn gpi_picks_an_action_no_source_policy_picks() {
    let f = 12u8;
    let psi = [
        [[1.0, 0.0], [0.6, 0.6], [0.0, 0.9]], // policy 1
        [[0.9, 0.0], [0.5, 0.5], [0.0, 1.0]], // policy 2
    ];
    let spec = TabularSpec {
        policies: 2,
        states: 1,
        actions: 3,
        features: 2,
        psi_frac_bits: f,
        w_frac_bits: f,
        psi: psi.iter().flatten().flatten().map(|&x| to_fixed_i16(x, f).unwrap()).collect(),
    };
    let blob = write_tabular(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let q = |w: [f64; 2]| model.task(&w.map(|x| to_fixed_i16(x, f).unwrap())).unwrap();
    let mut scratch = Scratch::<0>::new();
    let own = |j: usize, w: [f64; 2]| {
        let mut out = [0i64; 3];
        model.q_values(j, Input::State(0), &q(w), &mut Scratch::<0>::new(), &mut out).unwrap();
        (0..3).fold(0, |b, a| if out[a] > out[b] { a } else { b })
    };
    assert_eq!(own(0, [1.0, 0.0]), 0, "policy 1 picks a0 on its own task");
    assert_eq!(own(1, [0.0, 1.0]), 2, "policy 2 picks a2 on its own task");
    let d = model.gpi(Input::State(0), &q([1.0, 1.0]), &mut scratch).unwrap();
    assert_eq!((d.action, d.policy), (1, 0));
    let got = from_fixed(d.q, model.q_frac_bits());
    assert!((got - 1.2).abs() <= 2.0 * 2f64.powi(-13) * 1.2 + 2.0 * 2f64.powi(-13), "q = {got}");
}

/// Ties go to the lowest action, then to the lowest policy.
#[test]
fn ties_break_to_lowest_action_then_lowest_policy() {
    let f = 8u8;
    // Every (policy, action) has Q = 1 except a0 of both policies, which has Q = 0.
    let row = |a: usize| if a == 0 { [0.0] } else { [1.0] };
    let psi: Vec<i16> =
        (0..2).flat_map(|_| (0..3).map(move |a| to_fixed_i16(row(a)[0], f).unwrap())).collect();
    let spec = TabularSpec {
        policies: 2,
        states: 1,
        actions: 3,
        features: 1,
        psi_frac_bits: f,
        w_frac_bits: f,
        psi,
    };
    let blob = write_tabular(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let task = model.task(&[256]).unwrap();
    let d = model.gpi(Input::State(0), &task, &mut Scratch::<0>::new()).unwrap();
    assert_eq!((d.action, d.policy), (1, 0));
}
