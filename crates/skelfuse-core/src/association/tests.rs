//! Tests of the association's numbers: assignment against brute force, distances against a plain
//! per-joint reference, sizes, grouping, and the refusals.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use crate::Topology;
use proptest::prelude::*;

/// Every injective map of the smaller side into the larger, as (row, col) pairs.
fn all_matchings(rows: usize, cols: usize) -> Vec<Vec<Pair>> {
    fn extend(row: usize, rows: usize, cols: usize, taken: &mut Vec<bool>, current: &mut Vec<Pair>, out: &mut Vec<Vec<Pair>>) {
        if row == rows {
            out.push(current.clone());
            return;
        }
        for c in 0..cols {
            if !taken[c] {
                taken[c] = true;
                current.push((row, c));
                extend(row + 1, rows, cols, taken, current, out);
                current.pop();
                taken[c] = false;
            }
        }
    }
    let mut out = Vec::new();
    if rows <= cols {
        extend(0, rows, cols, &mut vec![false; cols], &mut Vec::new(), &mut out);
    } else {
        for m in all_matchings(cols, rows) {
            let mut flipped: Vec<Pair> = m.into_iter().map(|(c, r)| (r, c)).collect();
            flipped.sort_unstable();
            out.push(flipped);
        }
    }
    out
}

fn total(cost: &[f64], cols: usize, pairs: &[Pair]) -> f64 {
    pairs.iter().map(|&(r, c)| cost[r * cols + c]).sum()
}

fn is_matching(pairs: &[Pair], rows: usize, cols: usize) -> bool {
    let mut r: Vec<usize> = pairs.iter().map(|p| p.0).collect();
    let mut c: Vec<usize> = pairs.iter().map(|p| p.1).collect();
    let sorted = r.windows(2).all(|w| w[0] < w[1]);
    c.sort_unstable();
    c.dedup();
    r.dedup();
    sorted && c.len() == pairs.len() && r.iter().all(|&x| x < rows) && c.iter().all(|&x| x < cols)
}

fn matrix() -> impl Strategy<Value = (usize, usize, Vec<f64>)> {
    (0usize..=6, 0usize..=6).prop_flat_map(|(r, c)| {
        // Integer costs from a small range make ties common; the optimum's cost is still unique.
        let entries = prop_oneof![0.0f64..1000.0, (0u8..4).prop_map(f64::from)];
        (Just(r), Just(c), prop::collection::vec(entries, r * c))
    })
}

proptest! {
    #[test]
    fn assignment_is_optimal((rows, cols, cost) in matrix()) {
        let pairs = linear_sum_assignment(&cost, rows, cols).unwrap();
        prop_assert_eq!(pairs.len(), rows.min(cols));
        prop_assert!(is_matching(&pairs, rows, cols));
        let best = all_matchings(rows, cols).iter().map(|m| total(&cost, cols, m)).fold(f64::INFINITY, f64::min);
        let best = if rows.min(cols) == 0 { 0.0 } else { best };
        prop_assert!((total(&cost, cols, &pairs) - best).abs() <= 1e-9 * best.abs().max(1.0));
    }

    #[test]
    fn gated_assignment_is_the_cheapest_of_the_largest_allowed_matchings((rows, cols, cost) in matrix(), gate in 0.0f64..1000.0) {
        let pairs = gated_assignment(&cost, rows, cols, gate).unwrap();
        prop_assert!(is_matching(&pairs, rows, cols));
        prop_assert!(pairs.iter().all(|&(r, c)| cost[r * cols + c] <= gate));
        // Reference: over every full matching, keep its allowed pairs; most pairs first, then cost.
        let key = |m: &Vec<Pair>| {
            let kept: Vec<Pair> = m.iter().copied().filter(|&(r, c)| cost[r * cols + c] <= gate).collect();
            (kept.len(), total(&cost, cols, &kept))
        };
        let (count, cheapest) = all_matchings(rows, cols).iter().map(key)
            .fold((0, 0.0), |a, b| if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a });
        prop_assert_eq!(pairs.len(), count);
        prop_assert!((total(&cost, cols, &pairs) - cheapest).abs() <= 1e-9 * cheapest.max(1.0));
    }

    #[test]
    fn per_group_assignment_is_one_gated_assignment_per_group((rows, cols, cost) in matrix(), groups in prop::collection::vec(0i64..3, 6), gate in 0.0f64..1000.0) {
        let group_of_row = &groups[..rows];
        let col_of_row = gated_assignment_per_group(&cost, rows, cols, group_of_row, gate).unwrap();
        for g in 0..3 {
            let members: Vec<usize> = (0..rows).filter(|&r| group_of_row[r] == g).collect();
            let sub: Vec<f64> = members.iter().flat_map(|&r| cost[r * cols..(r + 1) * cols].iter().copied()).collect();
            let mut want = vec![None; members.len()];
            for (r, c) in gated_assignment(&sub, members.len(), cols, gate).unwrap() {
                want[r] = Some(c);
            }
            let got: Vec<Option<usize>> = members.iter().map(|&r| col_of_row[r]).collect();
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn distance_matrix_matches_a_per_joint_reference(
        n in 0usize..4, p in 0usize..3, seed in prop::collection::vec(-2000.0f64..2000.0, 3 * 4 * 5 * 2),
        levels in prop::collection::vec(0u8..4, 4 * 5), mirrored in any::<bool>(),
    ) {
        let j = 5;
        let mirror = [0usize, 2, 1, 4, 3];
        let joints = &seed[..n * j * 3];
        let skeletons = &seed[seed.len() - p * j * 3..];
        let confidence = &levels[..n * j];
        let bodies = Bodies::new(joints, confidence, j).unwrap();
        let got = distance_matrix_mm(&bodies, skeletons, mirrored.then_some(&mirror[..])).unwrap();
        prop_assert_eq!(got.len(), n * p);
        for b in 0..n {
            let conf = &confidence[b * j..(b + 1) * j];
            let none_seen = conf.iter().all(|&c| c < DISTANCE_LEVEL);
            let reference = |perm: &dyn Fn(usize) -> usize, s: usize| {
                let (mut sum, mut count) = (0.0, 0.0);
                for i in 0..j {
                    if none_seen || conf[perm(i)] >= DISTANCE_LEVEL {
                        let a = &joints[(b * j + perm(i)) * 3..][..3];
                        let t = &skeletons[(s * j + i) * 3..][..3];
                        sum += ((a[0] - t[0]).powi(2) + (a[1] - t[1]).powi(2) + (a[2] - t[2]).powi(2)).sqrt();
                        count += 1.0;
                    }
                }
                sum / count
            };
            for s in 0..p {
                let mut want = reference(&|i| i, s);
                if mirrored {
                    want = want.min(reference(&|i| mirror[i], s));
                }
                prop_assert!((got[b * p + s] - want).abs() <= 1e-9 * want.max(1.0));
            }
        }
    }

    #[test]
    fn body_size_scales_with_the_body(scale in 0.5f64..2.0, noise in prop::collection::vec(-20.0f64..20.0, 32 * 3)) {
        let t = Topology::k4abt_32();
        let (joints, confidence, bones, reference) = k4abt_body(&t, &noise);
        let scaled: Vec<f64> = joints.iter().map(|x| x * scale).collect();
        let both: Vec<f64> = joints.iter().chain(&scaled).copied().collect();
        let levels: Vec<u8> = confidence.iter().chain(&confidence).copied().collect();
        let sizes = body_sizes(&Bodies::new(&both, &levels, 32).unwrap(), &bones, &reference).unwrap();
        prop_assert!((sizes[1] / sizes[0] - scale).abs() < 1e-9);
    }
}

/// A K4ABT body with every bone at its reference length along a direction from `noise`, all MEDIUM.
fn k4abt_body(t: &Topology, noise: &[f64]) -> (Vec<f64>, Vec<u8>, Vec<Pair>, Vec<f64>) {
    let reference: Vec<f64> = t.reference_bone_lengths_mm().iter().map(|&r| f64::from(r)).collect();
    let mut joints = vec![0.0; 32 * 3];
    for &(p, c) in t.bones() {
        let d = [noise[3 * c] + 1.0, noise[3 * c + 1] + 50.0, noise[3 * c + 2]];
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        for a in 0..3 {
            joints[3 * c + a] = joints[3 * p + a] + d[a] / norm * reference[c];
        }
    }
    (joints, vec![MEASURED_LEVEL; 32], t.bones().to_vec(), reference)
}

#[test]
fn the_reference_body_has_size_one_and_too_few_bones_give_nan() {
    let t = Topology::k4abt_32();
    let (joints, mut confidence, bones, reference) = k4abt_body(&t, &[3.0; 96]);
    let size = |c: &[u8]| body_sizes(&Bodies::new(&joints, c, 32).unwrap(), &bones, &reference).unwrap()[0];
    assert!((size(&confidence) - 1.0).abs() < 1e-12);
    confidence.fill(DISTANCE_LEVEL);
    assert!(size(&confidence).is_nan());
}

#[test]
fn distance_is_mirror_invariant_and_falls_back_to_all_joints() {
    let j = 3;
    let mirror = [0usize, 2, 1];
    let skeleton = [0.0, 0.0, 0.0, -100.0, 0.0, 0.0, 100.0, 0.0, 0.0];
    let swapped = [0.0, 0.0, 0.0, 100.0, 0.0, 0.0, -100.0, 0.0, 0.0];
    let seen = [2u8; 3];
    let bodies = Bodies::new(&swapped, &seen, j).unwrap();
    assert_eq!(distance_matrix_mm(&bodies, &skeleton, Some(&mirror)).unwrap(), vec![0.0]);
    assert!((distance_matrix_mm(&bodies, &skeleton, None).unwrap()[0] - 400.0 / 3.0).abs() < 1e-12);
    let unseen = Bodies::new(&swapped, &[0u8; 3], j).unwrap();
    assert!((distance_matrix_mm(&unseen, &skeleton, None).unwrap()[0] - 400.0 / 3.0).abs() < 1e-12);
}

#[test]
fn grouping_joins_the_views_of_one_person_across_cameras() {
    // Two people 1 m apart, seen by cameras 0, 1 and 2 (camera 1 in the other order), plus a lone
    // body of camera 2 far from both.
    let j = 2;
    let person = |x: f64| vec![x, 0.0, 0.0, x, 500.0, 0.0];
    let joints: Vec<f64> = [person(0.0), person(1000.0), person(1010.0), person(5.0), person(-8.0), person(990.0), person(5000.0)].concat();
    let camera = [0i64, 0, 1, 1, 2, 2, 2];
    let levels = vec![2u8; 7 * j];
    let groups = group_bodies(&Bodies::new(&joints, &levels, j).unwrap(), &camera, None, 400.0).unwrap();
    assert_eq!(groups, vec![0, 1, 1, 0, 0, 1, 2]);
}

#[test]
fn refusals_name_the_input() {
    assert!(matches!(linear_sum_assignment(&[1.0, f64::NAN], 1, 2), Err(AssociationError::NotFinite { row: 0, col: 1, .. })));
    assert!(matches!(gated_assignment(&[1.0; 5], 2, 3, 1.0), Err(AssociationError::Length { what: "cost", expected: 6, got: 5 })));
    assert!(matches!(Bodies::new(&[0.0; 5], &[0; 2], 1), Err(AssociationError::Length { what: "joints_in_world", .. })));
    assert!(matches!(Bodies::new(&[], &[], 0), Err(AssociationError::NoJoints)));
    let bodies = Bodies::new(&[0.0; 6], &[2; 2], 2).unwrap();
    assert!(matches!(distance_matrix_mm(&bodies, &[0.0; 6], Some(&[1, 1])), Err(AssociationError::NotAPermutation { joint: 1, first: 0, second: 1 })));
    assert!(matches!(distance_matrix_mm(&bodies, &[0.0; 6], Some(&[0, 2])), Err(AssociationError::JointIndex { what: "mirror", position: 1, index: 2, .. })));
    assert!(matches!(body_sizes(&bodies, &[(0, 5)], &[0.0, 100.0]), Err(AssociationError::JointIndex { what: "bones", position: 0, index: 5, .. })));
    let message = gated_assignment_per_group(&[0.0; 4], 2, 2, &[0], 1.0).unwrap_err().to_string();
    assert_eq!(message, "group_of_row: expected 2 values, got 1");
}
