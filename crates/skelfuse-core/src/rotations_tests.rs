//! Tests of the rotation solver on a small leg-and-spine model (world = anatomical axes: x right,
//! y up, z back): exact on rigid motions of the rest pose, swing exact on any pose, continuous on
//! slow motions, orientations and the previous frame filling a degenerate twist, refusals.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use crate::quaternion;
use nalgebra::{Quaternion, UnitQuaternion};
use proptest::prelude::*;

const J: usize = 8;
const PELVIS: usize = 0;
const HIP_LEFT: usize = 3;
const HIP_RIGHT: usize = 4;

fn right() -> Vector3<f64> {
    Vector3::x()
}
fn up() -> Vector3<f64> {
    Vector3::y()
}
fn back() -> Vector3<f64> {
    Vector3::z()
}

/// pelvis, spine, neck, hip L, hip R, knee L, ankle L, foot L: the rest pose (mm).
fn rest_pose() -> Vec<Vector3<f64>> {
    let (l, d, f) = (-right(), -up(), -back());
    let hip = 100.0 * l + 40.0 * d;
    let knee = hip + 400.0 * d;
    let ankle = knee + 400.0 * d;
    vec![Vector3::zeros(), 200.0 * up(), 400.0 * up(), hip, -100.0 * l + 40.0 * d, knee, ankle, ankle + 150.0 * f]
}

fn model() -> RotationModel {
    let pose = rest_pose();
    let parents = vec![None, Some(0), Some(1), Some(0), Some(0), Some(3), Some(5), Some(6)];
    let segment = |from: usize, to: usize| {
        let d = pose[to] - pose[from];
        Some(Segment { from, to, rest_direction_in_world: d / d.norm() })
    };
    let segments = vec![segment(0, 1), segment(1, 2), None, segment(3, 5), None, segment(5, 6), segment(6, 7), None];
    let hips = TwistVector::Difference { head: HIP_LEFT, tail: HIP_RIGHT };
    let foot = TwistVector::Difference { head: 7, tail: 6 };
    let knee_bend = TwistVector::BendNormal([3, 5, 5, 6]);
    let reference = |joint, vector, rest: Vector3<f64>| TwistReference { joint, vector, rest_in_world: rest.normalize() };
    let references = vec![
        reference(0, hips, -right()),
        reference(1, hips, -right()),
        reference(3, knee_bend, (-up()).cross(&back())),
        reference(3, foot, -back()),
        reference(5, foot, -back()),
        reference(5, knee_bend, (-up()).cross(&back())),
        reference(6, TwistVector::Difference { head: 5, tail: 6 }, up()),
    ];
    // Some K4ABT-like axes: any rotation per joint will do (the solver only uses K Kᵀ = I).
    let k4abt = (0..J).map(|j| *UnitQuaternion::from_euler_angles(0.3 * j as f64, 0.1, -0.2).to_rotation_matrix().matrix()).collect();
    RotationModel { parents, segments, references, k4abt_rest_in_world: Some(k4abt), up_in_world: up(), back_in_world: back() }
}

fn flat(points: &[Vector3<f64>]) -> Vec<f64> {
    points.iter().flat_map(|p| [p.x, p.y, p.z]).collect()
}

fn matrices(rows: &[f64]) -> Vec<Matrix3<f64>> {
    rows.chunks_exact(9).map(Matrix3::from_row_slice).collect()
}

fn rows_of(m: &Matrix3<f64>) -> [f64; 9] {
    let mut out = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            out[3 * r + c] = m[(r, c)];
        }
    }
    out
}

fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (((a.transpose() * b).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

fn rotation(q: [f64; 4]) -> Matrix3<f64> {
    *UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix().matrix()
}

fn solve(solver: &mut RotationSolver, pose: &[Vector3<f64>], orientations: Option<Orientations<'_>>) -> Vec<Matrix3<f64>> {
    let mut out = vec![0.0; 9 * J];
    solver.solve_frame(&flat(pose), orientations, &mut out).unwrap();
    matrices(&out)
}

fn moved(pose: &[Vector3<f64>], r: &Matrix3<f64>, shift: Vector3<f64>) -> Vec<Vector3<f64>> {
    pose.iter().map(|p| r * p + shift).collect()
}

fn quaternion_strategy() -> impl Strategy<Value = [f64; 4]> {
    prop::array::uniform4(-1.0f64..1.0).prop_filter("not near zero", |q| q.iter().map(|v| v * v).sum::<f64>() > 0.05)
}

proptest! {
    #[test]
    fn a_rigidly_moved_rest_pose_gives_that_rotation_everywhere(q in quaternion_strategy(), x in -3000.0f64..3000.0, z in -3000.0f64..3000.0) {
        let r = rotation(q);
        let mut solver = RotationSolver::new(model()).unwrap();
        let g = solve(&mut solver, &moved(&rest_pose(), &r, Vector3::new(x, -900.0, z)), None);
        for (j, gj) in g.iter().enumerate() {
            prop_assert!(angle_deg(gj, &r) < 1e-5, "joint {j}: {}°", angle_deg(gj, &r));
        }
    }

    #[test]
    fn swing_carries_each_rest_segment_onto_the_segment(noise in prop::collection::vec(-40.0f64..40.0, 3 * J)) {
        let pose: Vec<Vector3<f64>> = rest_pose().iter().enumerate()
            .map(|(j, p)| p + Vector3::new(noise[3 * j], noise[3 * j + 1], noise[3 * j + 2])).collect();
        let model = model();
        let mut solver = RotationSolver::new(model.clone()).unwrap();
        let g = solve(&mut solver, &pose, None);
        for (j, segment) in model.segments.iter().enumerate() {
            prop_assert!((g[j].transpose() * g[j] - Matrix3::identity()).norm() < 1e-12);
            prop_assert!((g[j].determinant() - 1.0).abs() < 1e-12);
            if let Some(s) = segment {
                let bone = (pose[s.to] - pose[s.from]).normalize();
                prop_assert!((g[j] * s.rest_direction_in_world - bone).norm() < 1e-9, "joint {j}");
            }
        }
    }

    #[test]
    fn a_slow_noisy_turn_is_continuous(axis in prop::array::uniform3(-1.0f64..1.0), step_deg in 0.5f64..5.0,
                                       noise in prop::collection::vec(-3.0f64..3.0, 3 * J * 40)) {
        prop_assume!(Vector3::from(axis).norm() > 0.1);
        let axis = nalgebra::Unit::new_normalize(Vector3::from(axis));
        let mut solver = RotationSolver::new(model()).unwrap();
        let mut previous: Option<(Vec<Matrix3<f64>>, Vec<f64>)> = None;
        for t in 0..40 {
            let r = *nalgebra::Rotation3::from_axis_angle(&axis, (step_deg * t as f64).to_radians()).matrix();
            let pose: Vec<Vector3<f64>> = moved(&rest_pose(), &r, Vector3::zeros()).iter().enumerate()
                .map(|(j, p)| p + Vector3::new(noise[3 * (J * t + j)], noise[3 * (J * t + j) + 1], noise[3 * (J * t + j) + 2]))
                .collect();
            let g = solve(&mut solver, &pose, None);
            let rows: Vec<f64> = g.iter().flat_map(rows_of).collect();
            let mut q = vec![0.0; 4 * J];
            quaternion::from_matrices(&rows, previous.as_ref().map(|(_, q)| q.as_slice()), &mut q);
            for j in 0..J {
                prop_assert!((q[4 * j..4 * j + 4].iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
            }
            if let Some((before, q_before)) = &previous {
                for j in 0..J {
                    let jump = angle_deg(&before[j], &g[j]);
                    prop_assert!(jump < step_deg + 10.0, "frame {t} joint {j}: {jump}°");
                    let dot: f64 = (0..4).map(|i| q[4 * j + i] * q_before[4 * j + i]).sum();
                    prop_assert!(dot > 0.0, "frame {t} joint {j}: sign flip");
                }
            }
            previous = Some((g, q));
        }
    }
}

/// The rest pose turned by `r` with the hips' twist reference made degenerate (both hips at one point).
fn degenerate_hips(r: &Matrix3<f64>) -> Vec<Vector3<f64>> {
    let mut pose = moved(&rest_pose(), r, Vector3::zeros());
    pose[HIP_RIGHT] = pose[HIP_LEFT];
    pose
}

fn turn_about_the_spine() -> Matrix3<f64> {
    *nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.8).matrix()
}

#[test]
fn a_degenerate_twist_holds_the_previous_frame_until_reset() {
    let r = turn_about_the_spine();
    let mut solver = RotationSolver::new(model()).unwrap();
    let full = solve(&mut solver, &moved(&rest_pose(), &r, Vector3::zeros()), None);
    assert!(angle_deg(&full[PELVIS], &r) < 1e-6);
    let held = solve(&mut solver, &degenerate_hips(&r), None);
    assert!(angle_deg(&held[PELVIS], &r) < 1e-6, "{}°", angle_deg(&held[PELVIS], &r));
    solver.reset();
    let fresh = solve(&mut solver, &degenerate_hips(&r), None);
    assert!((angle_deg(&fresh[PELVIS], &r) - 0.8f64.to_degrees()).abs() < 1e-6, "no twist without a reference");
}

#[test]
fn an_agreeing_orientation_fixes_the_twist_and_a_disagreeing_one_is_ignored() {
    let r = turn_about_the_spine();
    let model = model();
    let k4abt = model.k4abt_rest_in_world.clone().unwrap();
    let rotations: Vec<f64> = k4abt.iter().flat_map(|k| rows_of(&(r * k))).collect();
    let present = vec![true; J];
    let given = Orientations { rotations_in_world: &rotations, present: &present };
    let mut solver = RotationSolver::new(model.clone()).unwrap();
    let g = solve(&mut solver, &degenerate_hips(&r), Some(given));
    assert!(angle_deg(&g[PELVIS], &r) < 1e-6);
    // Upside down: the orientation's bone axis is 180° off the pelvis bone, so it is not used.
    let flip = *nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).matrix();
    let flipped: Vec<f64> = k4abt.iter().flat_map(|k| rows_of(&(flip * r * k))).collect();
    let mut solver = RotationSolver::new(model).unwrap();
    let g = solve(&mut solver, &degenerate_hips(&r), Some(Orientations { rotations_in_world: &flipped, present: &present }));
    assert!((angle_deg(&g[PELVIS], &r) - 0.8f64.to_degrees()).abs() < 1e-6);
}

#[test]
fn a_sequence_is_the_frames_in_order() {
    let poses: Vec<f64> = (0..5)
        .flat_map(|t| flat(&moved(&rest_pose(), nalgebra::Rotation3::from_euler_angles(0.1 * t as f64, 0.2 * t as f64, 0.0).matrix(), Vector3::zeros())))
        .collect();
    let mut batch = RotationSolver::new(model()).unwrap();
    let mut out = vec![0.0; 5 * 9 * J];
    batch.solve_sequence(&poses, None, &mut out).unwrap();
    let mut single = RotationSolver::new(model()).unwrap();
    for t in 0..5 {
        let mut frame = vec![0.0; 9 * J];
        single.solve_frame(&poses[3 * J * t..3 * J * (t + 1)], None, &mut frame).unwrap();
        assert_eq!(frame, out[9 * J * t..9 * J * (t + 1)]);
    }
}

#[test]
fn bad_input_is_refused() {
    let mut solver = RotationSolver::new(model()).unwrap();
    let mut out = vec![0.0; 9 * J];
    let err = solver.solve_frame(&[0.0; 3 * (J - 1)], None, &mut out).unwrap_err();
    assert!(matches!(err, RotationError::Shape { what: "positions_mm", expected: 24, got: 21 }), "{err}");
    let mut pose = flat(&rest_pose());
    pose[3 * 5 + 1] = f64::NAN;
    let err = solver.solve_frame(&pose, None, &mut out).unwrap_err();
    assert!(err.to_string().contains("finite") && err.to_string().contains("joint 5"), "{err}");
    let mut seq = [flat(&rest_pose()), pose].concat();
    let mut seq_out = vec![0.0; 2 * 9 * J];
    let err = solver.solve_sequence(&seq, None, &mut seq_out).unwrap_err();
    assert!(err.to_string().contains("in frame 1"), "{err}");
    seq.pop();
    assert!(matches!(solver.solve_sequence(&seq, None, &mut seq_out), Err(RotationError::Shape { .. })));
    let rotations = vec![0.0; 9 * J];
    let err = solver
        .solve_frame(&flat(&rest_pose()), Some(Orientations { rotations_in_world: &rotations, present: &[true; 3] }), &mut out)
        .unwrap_err();
    assert!(matches!(err, RotationError::Shape { what: "has_orientation", .. }), "{err}");
}

#[test]
fn bad_models_are_refused() {
    let mut cycle = model();
    cycle.parents[1] = Some(2);
    cycle.parents[2] = Some(1);
    assert!(RotationSolver::new(cycle).unwrap_err().to_string().contains("tree"));
    let mut out_of_range = model();
    out_of_range.references[0].vector = TwistVector::Difference { head: J, tail: 0 };
    assert!(RotationSolver::new(out_of_range).unwrap_err().to_string().contains("out of range"));
    let mut not_unit = model();
    not_unit.segments[0] = Some(Segment { from: 0, to: 1, rest_direction_in_world: Vector3::new(0.0, 2.0, 0.0) });
    assert!(RotationSolver::new(not_unit).unwrap_err().to_string().contains("unit"));
    let mut tilted = model();
    tilted.back_in_world = Vector3::new(0.0, 0.6, 0.8);
    assert!(RotationSolver::new(tilted).unwrap_err().to_string().contains("perpendicular"));
}
