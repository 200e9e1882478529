//! Hint projection with the shipped default model: a pelvis path along +X (which the model, facing
//! +Z at frame 0, does not follow by itself at this training stage) is met exactly with
//! projection; keyframes too. Without projection the same request still samples.

use data::task::Task;
use generation::{HintPoint, Model, Request};
use motion::features::recover_joints;

fn default_model() -> Model {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/models/default");
    Model::load(&dir).expect("the shipped default model loads")
}

fn pelvis_error(rows: &[motion::features::FeatureRow], points: &[HintPoint]) -> f32 {
    let joints = recover_joints(rows);
    let mut worst = 0f32;
    for p in points {
        let q = joints[p.frame][p.joint];
        let d =
            ((q[0] - p.position[0]).powi(2) + (q[1] - p.position[1]).powi(2) + (q[2] - p.position[2]).powi(2)).sqrt();
        worst = worst.max(d);
    }
    worst
}

#[test]
fn projection_meets_a_pelvis_path_and_keyframes_exactly() {
    let g = default_model();
    let frames = 60;
    let points: Vec<HintPoint> = (0..frames).map(|f| HintPoint::at(f, 0, [f as f32 * 0.025, 0.93, 0.0])).collect();
    let mut req = Request { hint_points: Some(points.clone()), frames, steps: 8, seed: 3, ..Default::default() };
    let plain = g.generate(Task::Trajectory, &req, &mut |_, _| true).unwrap();
    req.hint_projection = true;
    let projected = g.generate(Task::Trajectory, &req, &mut |_, _| true).unwrap();
    let (e_plain, e_proj) = (pelvis_error(&plain, &points), pelvis_error(&projected, &points));
    assert!(e_proj < 2e-3, "projected: worst pelvis error {e_proj} m");
    assert!(e_plain > 10.0 * e_proj, "the plain sample differs: {e_plain} m (projection must be what meets the path)");
    assert!(projected.iter().flatten().all(|v| v.is_finite()));

    // In-betweening: keyframes 0, 30 and 59 of a motion the model generated itself, moved 0.4 m.
    let src = recover_joints(&plain);
    let mut poses = src.clone();
    for p in poses.iter_mut() {
        for j in p.iter_mut() {
            j[0] += 0.4;
        }
    }
    poses[0] = src[0]; // frame 0 stays at the origin (the representation pins it)
    let keys = vec![0, 30, 59];
    let req = Request {
        keyframes: Some(keys.clone()),
        keyframe_poses: Some(poses.clone()),
        source: Some(plain.clone()),
        frames,
        steps: 8,
        seed: 4,
        hint_projection: true,
        ..Default::default()
    };
    let out = g.generate(Task::Inbetween, &req, &mut |_, _| true).unwrap();
    let joints = recover_joints(&out);
    for &k in &keys {
        for j in 0..22 {
            let (a, b) = (joints[k][j], poses[k][j]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d < 2e-3, "keyframe {k} joint {j}: {d} m");
        }
    }
}

/// `PathMode`: `auto` warps a text's motion onto a pelvis-only path over the whole clip when hint
/// projection is on (the root then lies on the path on every frame, the feet locked), keeps the
/// model otherwise, and `warp` where it cannot apply is a typed error.
#[test]
fn path_modes_warp_where_they_apply_and_refuse_where_they_cannot() {
    use generation::PathMode;
    let g = default_model();
    let frames = 80;
    // An arc of radius 3 m at 0.8 m/s, a point every 4th frame as the page sketches it.
    let at = |f: usize| {
        let a = f as f32 * 0.04 / 3.0;
        [3.0 * a.sin(), 0.93, 3.0 * (1.0 - a.cos())]
    };
    let points: Vec<HintPoint> = (0..frames).step_by(4).map(|f| HintPoint::on_floor(f, 0, at(f))).collect();
    let enc =
        text::TextEncoder::load_f16(&text::weights::default_dir()).expect("the text encoder (motionlab text-encoder)");
    let e = enc.encode("a person walks forward").unwrap();
    let tokens = (e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap(), e.ids.len());
    let req = Request {
        text_tokens: Some(tokens.clone()),
        hint_points: Some(points.clone()),
        frames,
        steps: 6,
        seed: 2,
        hint_projection: true,
        foot_lock: true,
        path_mode: PathMode::Auto,
        ..Default::default()
    };
    let done = g.generate_detail(Task::TextTrajectory, &req, &mut |_, _| true).unwrap();
    assert!(done.warped, "auto warps a pelvis-only path with text and projection");
    assert!(done.glide_frames < frames / 4, "the walk covers the path: {} frames glide", done.glide_frames);
    let joints = recover_joints(&done.rows);
    assert_eq!(joints.len(), frames);
    for p in &points {
        let q = joints[p.frame][0];
        let d = ((q[0] - p.position[0]).powi(2) + (q[2] - p.position[2]).powi(2)).sqrt();
        assert!(d < 0.02, "frame {}: the warped pelvis is {d} m off the path", p.frame);
    }
    // Without projection, or without text for the task without text, auto leaves it to the model.
    let off = Request { hint_projection: false, ..req.clone() };
    assert!(!g.generate_detail(Task::TextTrajectory, &off, &mut |_, _| true).unwrap().warped);
    let no_text = Request { text_tokens: None, ..req.clone() };
    assert!(!g.generate_detail(Task::Trajectory, &no_text, &mut |_, _| true).unwrap().warped);
    let window = Request {
        hint_points: Some(points.iter().copied().filter(|p| (20..50).contains(&p.frame)).collect()),
        ..req.clone()
    };
    assert!(
        !g.generate_detail(Task::TextTrajectory, &window, &mut |_, _| true).unwrap().warped,
        "a path over a window is the model's"
    );
    let walk_text = Request { text_tokens: None, path_text_tokens: Some(tokens), ..req.clone() };
    assert!(
        g.generate_detail(Task::Trajectory, &walk_text, &mut |_, _| true).unwrap().warped,
        "the walk caption stands in for the text"
    );
    // A text whose motion stays in place: auto moves its root onto the path instead (it glides,
    // and says so), still meeting the points.
    let e = enc.encode("a person waves with the right hand").unwrap();
    let wave = Request {
        text_tokens: Some((e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap(), e.ids.len())),
        ..req.clone()
    };
    let w = g.generate_detail(Task::TextTrajectory, &wave, &mut |_, _| true).unwrap();
    let joints = recover_joints(&w.rows);
    for p in &points {
        let q = joints[p.frame][0];
        assert!(((q[0] - p.position[0]).powi(2) + (q[2] - p.position[2]).powi(2)).sqrt() < 0.02, "frame {}", p.frame);
    }
    assert!(
        w.warped || w.glide_frames == frames,
        "either warped, or moved onto the path and every frame reported gliding ({})",
        w.glide_frames
    );
    // `warp` on a hint that controls a wrist, or on a task without a path: typed errors.
    let mut wrist = req.clone();
    wrist.path_mode = PathMode::Warp;
    wrist.hint_points.as_mut().unwrap()[3].joint = 20;
    let e = g.generate_detail(Task::TextTrajectory, &wrist, &mut |_, _| true).unwrap_err();
    assert!(e.to_string().contains("pelvis"), "{e}");
    let text_only = Request { hint_points: None, path_mode: PathMode::Warp, ..req.clone() };
    assert!(g.generate_detail(Task::Text, &text_only, &mut |_, _| true).is_err());
}

/// The shown motion is one rigid skeleton that meets a projected wrist hint inside it: every
/// hinted point within the arm's reach (collar to wrist) is met within 1 mm, one beyond it is
/// missed by exactly how far it is out of reach, and a BVH of it reads back as it is.
#[test]
fn the_shown_motion_is_rigid_and_meets_its_hint_where_the_arm_reaches() {
    let g = default_model();
    let frames = 80;
    // A right-wrist circle in front of the chest (joint 21), a point every 4th frame.
    let points: Vec<HintPoint> = (0..frames)
        .step_by(4)
        .map(|f| {
            let a = f as f32 / 8.0;
            HintPoint::at(f, 21, [-0.3 + 0.15 * a.cos(), 1.25 + 0.15 * a.sin(), 0.3])
        })
        .collect();
    let req = Request {
        hint_points: Some(points.clone()),
        frames,
        steps: 8,
        seed: 5,
        hint_projection: true,
        ..Default::default()
    };
    let done = g.generate_detail(Task::Trajectory, &req, &mut |_, _| true).unwrap();
    assert_eq!(done.targets.len(), points.len(), "the finished generation keeps the targets it was projected onto");
    let shown = done.shown();
    let m = &shown.motion;
    assert!(
        motion::rigid::bone_length_spread(m).iter().all(|s| *s < 1e-4),
        "one rigid skeleton: {:?}",
        motion::rigid::bone_length_spread(m)
    );
    let fit = motion::rigid::fit_rigid(m);
    let arm = fit.bone_lengths[17] + fit.bone_lengths[19] + fit.bone_lengths[21];
    let (mut met, mut out) = (0, 0);
    for p in &points {
        let pose = &m.poses[p.frame];
        let miss = motion::quat::norm(motion::quat::sub(pose[21], p.position));
        let beyond = motion::quat::norm(motion::quat::sub(p.position, pose[14])) - arm;
        if beyond < -1e-3 {
            assert!(miss < 1e-3, "frame {}: reachable, missed by {miss} m", p.frame);
            met += 1;
        } else {
            assert!(
                (miss - beyond.max(0.0)).abs() < 2e-3,
                "frame {}: {beyond} m out of reach, missed by {miss}",
                p.frame
            );
            out += 1;
        }
    }
    assert!(met > 0, "some points are within reach ({met} met, {out} out of reach)");
    assert!(
        (shown.target_miss_m
            - points
                .iter()
                .map(|p| motion::quat::norm(motion::quat::sub(m.poses[p.frame][21], p.position)))
                .fold(0.0, f32::max))
        .abs()
            < 1e-5
    );
    // A BVH of the shown motion reads back as it (the file is what was seen).
    let bvh = motion::io::bvh_export::export_bvh(m);
    let back = motion::io::bvh::import_bvh(&bvh).unwrap();
    assert_eq!(back.poses.len(), m.poses.len());
    assert!(motion::skeleton::max_joint_distance(&back.poses, &m.poses) < 1e-3);
}
