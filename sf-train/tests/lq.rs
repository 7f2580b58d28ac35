//! The LQ reference (`sf_train::lq`, `sf-train lq gpi`) against independent f64 computations:
//! ψ against forward propagation of the first and second moments, the greedy step against
//! gradient ascent and a grid with projected-gradient refinement, the checks on
//! configs/lq-example.toml, checks that can fail, and the command line.
// The reference computations index matrices as the formulas do, on purpose.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::needless_range_loop)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::lq::greedy::{argmax_unboxed, box_max_quadratic_2d};
use sf_train::lq::psi::{Psi, System};
use sf_train::lq::report::{bound_holds, gpi_report, transfer_bound};
use sf_train::lq::spec::Spec;

fn example_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/lq-example.toml")
}

fn example_text() -> String {
    std::fs::read_to_string(example_path()).unwrap()
}

fn example(rollouts: usize) -> Spec {
    let mut spec = Spec::parse(&example_text(), "lq-example.toml").unwrap();
    spec.mc.rollouts = rollouts;
    spec
}

// ---------------------------------------------------------------------------------------------
// ψ: forward propagation of E[s_t] and E[s_t s_tᵀ], written here from plain loops.

type M = Vec<Vec<f64>>;

fn to_m(a: &DMatrix<f64>) -> M {
    (0..a.nrows()).map(|i| (0..a.ncols()).map(|j| a[(i, j)]).collect()).collect()
}

fn mul(a: &M, b: &M) -> M {
    let (r, k, c) = (a.len(), b.len(), b[0].len());
    (0..r).map(|i| (0..c).map(|j| (0..k).map(|t| a[i][t] * b[t][j]).sum()).collect()).collect()
}

fn tr(a: &M) -> M {
    (0..a[0].len()).map(|j| (0..a.len()).map(|i| a[i][j]).collect()).collect()
}

fn add(a: &M, b: &M) -> M {
    a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p + q).collect()).collect()
}

fn col(v: &[f64]) -> M {
    v.iter().map(|x| vec![*x]).collect()
}

/// `E φ(x)` from `E x` and `E x xᵀ`, in the documented order: 1, x_i, x_i x_j (i ≤ j).
fn expected_phi(mean: &[f64], second: &M) -> Vec<f64> {
    let p = mean.len();
    let mut out = vec![1.0];
    out.extend_from_slice(mean);
    for i in 0..p {
        for j in i..p {
            out.push(second[i][j]);
        }
    }
    out
}

/// `Σ_t γ^t E φ(x_t)` for t = 0 … T with γ^T < 1e-16: x_0 = [s; a], then `s' = A s + B a + ε`,
/// `a = −K s`. The mean and the second moment propagate as `μ' = F μ`, `S' = F S Fᵀ + Σ`.
fn psi_forward(sys: &System, k: &DMatrix<f64>, s: &[f64], a: &[f64]) -> Vec<f64> {
    let (n, m) = (sys.n(), sys.m());
    let (am, bm, sig, km) = (to_m(&sys.a), to_m(&sys.b), to_m(&sys.noise_cov), to_m(k));
    let x0: Vec<f64> = [s, a].concat();
    let mut total = expected_phi(&x0, &mul(&col(&x0), &tr(&col(&x0))));
    // s_1: mean A s + B a, second moment μμᵀ + Σ.
    let mean1: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| am[i][j] * s[j]).sum::<f64>() + (0..m).map(|j| bm[i][j] * a[j]).sum::<f64>())
        .collect();
    let mut mu = col(&mean1);
    let mut ss = add(&mul(&mu, &tr(&mu)), &sig);
    // L = [I; −K], F = A − BK.
    let mut l = vec![vec![0.0; n]; n + m];
    for i in 0..n {
        l[i][i] = 1.0;
    }
    for i in 0..m {
        for j in 0..n {
            l[n + i][j] = -km[i][j];
        }
    }
    let bk = mul(&bm, &km);
    let f: M = am.iter().zip(&bk).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p - q).collect()).collect();
    let mut disc = sys.gamma;
    while disc > 1e-18 {
        let mx = mul(&l, &mu);
        let sx = mul(&mul(&l, &ss), &tr(&l));
        let mean: Vec<f64> = mx.iter().map(|r| r[0]).collect();
        for (t, e) in total.iter_mut().zip(expected_phi(&mean, &sx)) {
            *t += disc * e;
        }
        mu = mul(&f, &mu);
        ss = add(&mul(&mul(&f, &ss), &tr(&f)), &sig);
        disc *= sys.gamma;
    }
    total
}

fn max_rel_err(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / x.abs().max(1.0)).fold(0.0, f64::max)
}

fn points() -> Vec<([f64; 2], [f64; 2])> {
    vec![
        ([0.5, 0.0], [0.0, 0.0]),
        ([-0.3, 0.4], [0.2, -0.1]),
        ([1.5, -2.0], [3.0, 0.7]),
        ([0.0, 0.0], [-1.0, 1.0]),
    ]
}

#[test]
fn psi_equals_forward_moment_propagation_to_1e_9() {
    let spec = example(2);
    let mut gains: Vec<DMatrix<f64>> = spec.sources.iter().map(|s| s.k.clone()).collect();
    // Gains that no Riccati equation produced, including a marginal closed loop (ρ = 1).
    gains.push(DMatrix::from_row_slice(2, 2, &[0.8, 1.5, 1.2, 0.3]));
    gains.push(DMatrix::zeros(2, 2));
    for noise in [true, false] {
        let mut sys = spec.system.clone();
        if !noise {
            sys.noise_cov = DMatrix::zeros(2, 2);
        }
        for k in &gains {
            let psi = sys.psi(k).unwrap();
            for (s, a) in points() {
                let want = psi_forward(&sys, k, &s, &a);
                let got = psi.at(&[s[0], s[1], a[0], a[1]]);
                let err = max_rel_err(&got, &want);
                assert!(err < 1e-9, "K = {k}, noise {noise}, (s, a) = ({s:?}, {a:?}): error {err:.2e}");
            }
        }
    }
}

#[test]
fn a_wrong_psi_fails_the_forward_check() {
    let spec = example(2);
    let k = &spec.sources[0].k;
    let mut psi: Psi = spec.system.psi(k).unwrap();
    psi.forms[9].m[(1, 1)] += 1e-6; // ψ of s2² off by 1e-6·s2²
    let (s, a) = ([-0.3, 0.4], [0.2, -0.1]);
    let err = max_rel_err(&psi.at(&[s[0], s[1], a[0], a[1]]), &psi_forward(&spec.system, k, &s, &a));
    assert!(err > 1e-9, "the perturbed ψ passed ({err:.2e})");
}

#[test]
fn riccati_q_star_equals_the_psi_of_its_gain() {
    let spec = example(2);
    for t in &spec.tests {
        let Some((_, sol)) = &t.lqr else { continue };
        let psi = spec.system.psi(&sol.k).unwrap();
        for (s, a) in points() {
            let x = [s[0], s[1], a[0], a[1]];
            let via_psi: f64 = psi.at(&x).iter().zip(&t.w).map(|(p, w)| p * w).sum();
            let exact = sol.q_star.eval(&x);
            assert!(
                (via_psi - exact).abs() < 1e-9 * exact.abs().max(1.0),
                "{}: {via_psi} vs {exact}",
                t.name
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The greedy step.

/// Gradient ascent with step 1/L on `const + gᵀa + aᵀHa` until the gradient vanishes.
fn gradient_ascent(c: f64, g: &[f64], h: &[f64]) -> (Vec<f64>, f64) {
    let m = g.len();
    let lip: f64 = (0..m).map(|i| (0..m).map(|j| 2.0 * h[i * m + j].abs()).sum::<f64>()).fold(0.0, f64::max);
    let mut a = vec![0.0; m];
    for _ in 0..1_000_000 {
        let grad: Vec<f64> =
            (0..m).map(|i| g[i] + 2.0 * (0..m).map(|j| h[i * m + j] * a[j]).sum::<f64>()).collect();
        if grad.iter().map(|x| x.abs()).fold(0.0, f64::max) < 1e-14 {
            break;
        }
        for i in 0..m {
            a[i] += grad[i] / lip;
        }
    }
    let v = c
        + (0..m).map(|i| g[i] * a[i] + a[i] * (0..m).map(|j| h[i * m + j] * a[j]).sum::<f64>()).sum::<f64>();
    (a, v)
}

#[test]
fn the_unboxed_step_matches_gradient_ascent() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..200 {
        let m = 2 + case % 3;
        // H = −(CCᵀ + 0.2 I): negative definite, condition number at most ~ (m + 0.2)/0.2.
        let cm: Vec<f64> = (0..m * m).map(|_| rng.random_range(-1.0..1.0)).collect();
        let h: Vec<f64> = (0..m * m)
            .map(|k| {
                let (i, j) = (k / m, k % m);
                -((0..m).map(|t| cm[i * m + t] * cm[j * m + t]).sum::<f64>() + if i == j { 0.2 } else { 0.0 })
            })
            .collect();
        let g: Vec<f64> = (0..m).map(|_| rng.random_range(-2.0..2.0)).collect();
        let c = rng.random_range(-1.0..1.0);
        let (a, v) = argmax_unboxed(c, &g, &h).unwrap();
        let (a2, v2) = gradient_ascent(c, &g, &h);
        assert!((v - v2).abs() < 1e-9, "case {case}: {v} vs {v2}");
        for (x, y) in a.iter().zip(&a2) {
            assert!((x - y).abs() < 1e-7, "case {case}: {a:?} vs {a2:?}");
        }
    }
}

fn q2(c: &[f64; 6], a: [f64; 2]) -> f64 {
    c[0] + c[1] * a[0] + c[2] * a[1] + c[3] * a[0] * a[0] + c[4] * a[0] * a[1] + c[5] * a[1] * a[1]
}

/// An independent box maximum: every local maximum of a 41 × 41 grid, refined by projected
/// gradient ascent with step 1/L; the best.
fn box_max_by_search(c: &[f64; 6]) -> f64 {
    let n = 41;
    let at = |i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
    let grid: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| q2(c, [at(i), at(j)])).collect()).collect();
    let lip = 2.0 * c[3].abs() + c[4].abs() + 2.0 * c[5].abs() + 1e-12;
    let mut best = f64::NEG_INFINITY;
    for i in 0..n {
        for j in 0..n {
            let v = grid[i][j];
            let neighbours = (i.saturating_sub(1)..(i + 2).min(n))
                .flat_map(|p| (j.saturating_sub(1)..(j + 2).min(n)).map(move |q| (p, q)));
            if neighbours.clone().any(|(p, q)| grid[p][q] > v) {
                continue;
            }
            let mut a = [at(i), at(j)];
            for _ in 0..200_000 {
                let g = [c[1] + 2.0 * c[3] * a[0] + c[4] * a[1], c[2] + c[4] * a[0] + 2.0 * c[5] * a[1]];
                let next = [(a[0] + g[0] / lip).clamp(-1.0, 1.0), (a[1] + g[1] / lip).clamp(-1.0, 1.0)];
                let moved = (next[0] - a[0]).abs().max((next[1] - a[1]).abs());
                a = next;
                if moved < 1e-16 {
                    break;
                }
            }
            best = best.max(q2(c, a));
        }
    }
    best
}

#[test]
fn the_box_step_matches_grid_search_with_projected_gradient_refinement() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut concave, mut other) = (0, 0);
    let mut case = 0;
    while case < 400 {
        // Curvatures at least 0.05 in size, so that fixed-step ascent converges within its
        // budget; the degenerate cases (zero curvature, singular H) are below.
        let curv = |rng: &mut ChaCha8Rng| {
            let x: f64 = rng.random_range(0.05..2.0);
            if rng.random::<bool>() {
                x
            } else {
                -x
            }
        };
        let c = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            curv(&mut rng),
            rng.random_range(-2.0..2.0),
            curv(&mut rng),
        ];
        let det = 4.0 * c[3] * c[5] - c[4] * c[4];
        if det.abs() < 0.05 {
            continue;
        }
        case += 1;
        if c[3] < 0.0 && det > 0.0 {
            concave += 1
        } else {
            other += 1
        }
        let (a, v) = box_max_quadratic_2d(c);
        assert!(a[0].abs() <= 1.0 && a[1].abs() <= 1.0, "{c:?}: {a:?} outside the box");
        assert!((q2(&c, a) - v).abs() < 1e-12);
        let search = box_max_by_search(&c);
        assert!((v - search).abs() < 1e-9, "{c:?}: enumeration {v} at {a:?}, search {search}");
    }
    assert!(concave > 50 && other > 150, "{concave} concave, {other} not");
}

#[test]
fn degenerate_quadratics_are_never_beaten_by_a_fine_grid() {
    let cases = [
        [0.0, 0.3, -0.2, 0.0, 0.0, 0.0],  // linear: a corner
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],   // constant
        [0.1, 0.5, 0.0, 0.0, 0.0, -1.0],  // linear in a1, concave in a2
        [0.0, 0.0, 0.0, -1.0, 2.0, -1.0], // −(a1 − a2)²: a line of maxima
        [0.0, 0.2, -0.2, -1.0, 2.0, -1.0],
        [0.0, 0.0, 0.0, 0.0, 1.0, 0.0], // a1·a2
    ];
    for c in cases {
        let (a, v) = box_max_quadratic_2d(c);
        assert!(a[0].abs() <= 1.0 && a[1].abs() <= 1.0);
        let n = 401;
        let at = |i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
        let grid = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| q2(&c, [at(i), at(j)]))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(v >= grid - 1e-12, "{c:?}: {v} below the grid's {grid}");
        assert!(v <= grid + 1e-4, "{c:?}: {v} far above the grid's {grid}");
    }
}

// ---------------------------------------------------------------------------------------------
// The checks on the shipped example, and checks that can fail.

#[test]
fn the_bound_and_the_gpi_theorem_hold_on_every_example_test_task() {
    let spec = example(40);
    let report = gpi_report(&spec, |_, _| {}).unwrap();
    assert!(report.phi_max > 1.0);
    for t in &report.tests {
        assert!(t.checks_pass, "{}: a check failed", t.name);
        assert_eq!(t.sources_outside_box, 0, "{}", t.name);
        for q in &t.queries {
            assert_eq!(q.gpi_theorem_boxed, Some(true), "{} at {:?}", t.name, q.s);
            assert_ne!(q.gpi_theorem_unboxed, Some(false), "{} at {:?}", t.name, q.s);
            if t.lqr {
                assert_eq!(q.bound_holds_boxed, Some(true), "{} at {:?}", t.name, q.s);
                assert_eq!(q.bound_holds_unboxed, Some(true), "{} at {:?}", t.name, q.s);
            }
        }
    }
    assert_eq!(report.tests.iter().filter(|t| t.lqr).count(), 2);
    assert!(
        report.tests.iter().any(|t| t.unboxed_refused.is_some()),
        "the force-bonus task is refused unboxed"
    );
    assert!(report.all_checks_pass);
}

/// The example's system without noise, one source far from the test task: every rollout is
/// the same, so the intervals are exact points and the gap is exact.
fn deterministic_far_spec() -> Spec {
    let text = example_text()
        .replace("noise_cov = [[1e-4, 0.0], [0.0, 1e-4]]", "")
        .replace("Q = [[1.0, 0.0], [0.0, 0.0]]", "Q = [[0.01, 0.0], [0.0, 0.01]]");
    let mut spec = Spec::parse(&text, "far.toml").unwrap();
    spec.sources.truncate(1);
    spec.tests.truncate(2);
    spec.mc.rollouts = 2;
    spec
}

#[test]
fn a_too_small_phi_max_fails_the_bound() {
    let spec = deterministic_far_spec();
    let report = gpi_report(&spec, |_, _| {}).unwrap();
    assert!(report.all_checks_pass, "with the measured φ_max every check passes");
    let mut caught = 0;
    for t in report.tests.iter().filter(|t| t.lqr) {
        for q in &t.queries {
            let (star, gpi) = (q.q_star.unwrap(), q.q_gpi_boxed.unwrap());
            assert_eq!(gpi.half_width, 0.0, "deterministic rollouts");
            assert!(star - gpi.mean > 1e-6, "{}: a real gap ({})", t.name, star - gpi.mean);
            let d = t.min_distance.unwrap();
            assert!(bound_holds(star, &gpi, transfer_bound(spec.system.gamma, report.phi_max, d, 0.0)));
            if !bound_holds(star, &gpi, transfer_bound(spec.system.gamma, 0.0, d, 0.0)) {
                caught += 1;
            }
        }
    }
    assert_eq!(caught, 2 * spec.queries.len(), "φ_max = 0 must fail at every point");
}

// ---------------------------------------------------------------------------------------------
// The command line.

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sf-train")).args(args).output().unwrap()
}

fn tmp(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sf-train-lq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_specs_are_refused_naming_the_field() {
    let good = example_text();
    let cases = [
        ("gamma = 0.9", "gamma = 1.0", "gamma: 1 is outside (0, 1)"),
        ("gamma = 0.9", "gamma = nan", "gamma: NaN is outside (0, 1)"),
        (
            "A = [[1.0, 0.1], [0.0, 0.9]]",
            "A = [[1.0, 0.1, 0.0], [0.0, 0.9, 0.0]]",
            "system.A: is 2 × 3; A must be square",
        ),
        (
            "B = [[0.0, 0.1], [0.1, 0.0]]",
            "B = [[0.0, 0.1], [0.1, 0.0], [0.0, 0.0]]",
            "system.B: has 3 rows, expected 2",
        ),
        ("noise_cov = [[1e-4, 0.0]", "noise_cov = [[nan, 0.0]", "system.noise_cov[0][0]: NaN is not finite"),
        (
            "noise_cov = [[1e-4, 0.0]",
            "noise_cov = [[-1e-4, 0.0]",
            "system.noise_cov: is not positive semi-definite",
        ),
        (
            "Q = [[1.0, 0.0], [0.0, 0.0]]\nR = [[1.0, 0.0], [0.0, 1.0]]",
            "K = [[0.0, -2.0], [0.0, 0.0]]",
            "source[0].K: the closed loop A − BK has γ·ρ(A − BK)² = 1.089000 ≥ 1",
        ),
        (
            "R = [[2.0, 0.0], [0.0, 0.5]]",
            "R = [[2.0, 0.0], [0.0, 0.0]]",
            "source[2].R: is not positive definite",
        ),
        ("w = [-0.09, 0.6, 0.0,", "w = [0.6, 0.0,", "test[2].w: has 14 entries, expected 15"),
        ("rollouts = 1000", "rollouts = 1", "rollouts: 1 is below 2"),
        ("rollouts = 1000", "rollout = 1000", "unknown field `rollout`"),
        ("s = [0.5, 0.0]", "s = [0.5]", "query[0].s: has 1 entries, expected 2"),
    ];
    for (from, to, want) in cases {
        assert!(good.contains(from), "the example has no {from:?}");
        let path = tmp("bad.toml", &good.replacen(from, to, 1));
        let out = run(&["lq", "gpi", "--spec", path.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{to:?}: {err}");
        assert!(err.contains(want), "{to:?}: stderr {err:?} should contain {want:?}");
        assert_eq!(err.matches(want).count(), 1, "named once: {err}");
        assert!(out.stdout.is_empty());
    }
    let out = run(&["lq", "gpi", "--spec", example_path().to_str().unwrap(), "--rollouts", "1"]);
    assert_eq!(out.status.code(), Some(2), "a bad flag value is a usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("must be at least 2"));
    let out = run(&["lq", "gpi", "--spec", "no/such.toml"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--spec no/such.toml: not found"));
}

#[test]
fn json_output_parses_and_has_the_documented_fields() {
    let spec = example_path();
    let out = run(&["lq", "gpi", "--spec", spec.to_str().unwrap(), "--rollouts", "20", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    assert_eq!(v["n"], 2);
    assert_eq!(v["m"], 2);
    assert_eq!(v["features"].as_array().unwrap().len(), 15);
    assert_eq!(v["monte_carlo"]["rollouts"], 20);
    assert_eq!(v["monte_carlo"]["horizon"], 263);
    assert!(v["phi_max"].as_f64().unwrap() > 1.0);
    assert!(v["phi_max_meaning"].as_str().unwrap().starts_with("measured"));
    assert_eq!(v["all_checks_pass"], true);
    let sources = v["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 3);
    assert_eq!(sources[0]["psi"][0]["psi"].as_array().unwrap().len(), 15);
    let tests = v["tests"].as_array().unwrap();
    assert_eq!(tests.len(), 4);
    let q = &tests[0]["queries"][0];
    for field in [
        "gpi_action_boxed",
        "gpi_action_unboxed",
        "q_sources",
        "q_sources_mc",
        "q_best_source",
        "q_gpi_boxed",
        "q_gpi_unboxed",
        "q_star",
        "q_star_mc",
        "gap_boxed",
        "gpi_theorem_boxed",
        "bound_holds_boxed",
    ] {
        assert!(!q[field].is_null(), "tests[0].queries[0].{field} is missing or null");
    }
    assert!(tests[0]["bound"].as_f64().unwrap() > 0.0);
    assert!(tests[3]["unboxed_refused"].as_str().unwrap().contains("not strictly concave"));
    assert!(tests[3]["queries"][0]["gpi_action_unboxed"].is_null());
    assert!(String::from_utf8_lossy(&out.stderr).contains("rollouts × 263 steps"));
}

#[test]
fn a_start_state_outside_the_region_fails_a_check_with_exit_3() {
    // From s0 = (6, 0) the source gains act outside [−1, 1]², so the box GPI theorem's premise
    // fails, and the command says so with the exit status of a failed check.
    let text = example_text().replacen("s = [0.5, 0.0]", "s = [6.0, 0.0]", 1);
    let path = tmp("far.toml", &text);
    let out = run(&["lq", "gpi", "--spec", path.to_str().unwrap(), "--rollouts", "5", "--json"]);
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["all_checks_pass"], false);
    assert!(v["tests"][0]["sources_outside_box"].as_u64().unwrap() > 0);
    assert_eq!(v["tests"][0]["checks_pass"], false);
}
