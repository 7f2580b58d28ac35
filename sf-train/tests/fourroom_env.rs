//! The four-room environment's rules.

use sf_train::env::Env;
use sf_train::tabular::env::TabularEnv;
use sf_train::tabular::fourroom::{FourRoom, FEATURES};

const UP: usize = 0;
const RIGHT: usize = 1;
const DOWN: usize = 2;
const LEFT: usize = 3;

fn walk(env: &mut FourRoom, s: usize, actions: &[usize]) -> (usize, Vec<f64>, bool) {
    let mut phi = vec![0.0; FEATURES];
    let mut total = vec![0.0; FEATURES];
    env.set_state(s);
    let mut s = s;
    let mut done = false;
    for &a in actions {
        let (s2, d) = env.step(a, &mut phi);
        total.iter_mut().zip(&phi).for_each(|(t, p)| *t += p);
        s = s2;
        done = d;
    }
    (s, total, done)
}

#[test]
fn layout_and_state_space() {
    let mut env = FourRoom::new();
    assert_eq!(env.cells(), 104);
    assert_eq!(env.objects(), 6);
    assert_eq!(env.states(), 104 * 64);
    let s0 = env.reset(0);
    // Walls: from the top-left corner, up and left do not move.
    assert_eq!(walk(&mut env, s0, &[UP, LEFT]).0, s0);
}

#[test]
fn an_object_is_picked_once_and_the_goal_ends_the_episode() {
    let mut env = FourRoom::new();
    let s0 = env.reset(0);
    // Start (1,1) → object 'a' at (2,4): down once, right three times.
    let (s, phi, _) = walk(&mut env, s0, &[DOWN, RIGHT, RIGHT, RIGHT]);
    assert_eq!(phi, vec![1.0, 0.0, 0.0, 0.0]);
    // Step off and back on: nothing more to pick.
    let (s, phi, _) = walk(&mut env, s, &[LEFT, RIGHT]);
    assert_eq!(phi, vec![0.0; 4]);
    assert_ne!(s, s0);
    // From (2,4) to the goal (11,11) through the right-hand doorway (3,6) and (7,9).
    let path = [
        DOWN, RIGHT, RIGHT, RIGHT, RIGHT, RIGHT, DOWN, DOWN, DOWN, DOWN, DOWN, DOWN, DOWN, DOWN, RIGHT, RIGHT,
    ];
    let (_, phi, done) = walk(&mut env, s, &path);
    assert!(done);
    assert_eq!(phi[3], 1.0);
}
