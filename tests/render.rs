//! The renderer: camera projection properties, outward faces, and a GIF of a real env that
//! decodes to the frames written, with the robot in view and motion between frames.

use pfg::math::{Pose, Real, Vec3};
use pfg::render::{Camera, GifWriter, Primitive, Rgb, View, env_scene, follow_camera, scene};
use pfg::rl::VecEnv;
use pfg::task::LocoManip;

fn cam() -> Camera {
    Camera {
        eye: Vec3::new(-2.0, 0.0, 0.0),
        target: Vec3::zeros(),
        fov: 60f64.to_radians(),
        width: 400,
        height: 300,
    }
}

#[test]
fn projection_matches_the_pinhole_model() {
    let c = cam();
    // The look-at point is the image centre, at its distance.
    let p = c.project(&Vec3::zeros()).unwrap();
    assert!((p.x - 200.0).abs() < 1e-9 && (p.y - 150.0).abs() < 1e-9);
    assert!((p.depth - 2.0).abs() < 1e-12);
    // Looking along +x with z up, world −y is to the right and +z up (rows grow downward).
    let k = 150.0 / (30f64.to_radians()).tan();
    let right = c.project(&Vec3::new(0.0, -0.5, 0.0)).unwrap();
    assert!((right.x - (200.0 + k * 0.5 / 2.0)).abs() < 1e-9);
    let up = c.project(&Vec3::new(0.0, 0.0, 0.5)).unwrap();
    assert!((up.y - (150.0 - k * 0.5 / 2.0)).abs() < 1e-9);
    // A point at the top edge of the field of view lands on row 0.
    let edge = c
        .project(&Vec3::new(0.0, 0.0, 2.0 * 30f64.to_radians().tan()))
        .unwrap();
    assert!(edge.y.abs() < 1e-9);
    // Behind the eye: not drawn.
    assert!(c.project(&Vec3::new(-3.0, 0.0, 0.0)).is_none());
    // Twice as far, half the pixel radius.
    assert!((c.pixel_radius(0.1, 4.0) * 2.0 - c.pixel_radius(0.1, 2.0)).abs() < 1e-12);
    // The follow camera sits at the requested distance and elevation.
    let f = Camera::follow(Vec3::new(1.0, 2.0, 0.3), 0.7, 0.4, 2.5, (64, 48));
    assert!(((f.eye - f.target).norm() - 2.5).abs() < 1e-12);
    assert!(((f.eye.z - 0.3) / 2.5 - 0.4f64.sin()).abs() < 1e-12);
}

/// Every face's normal points away from the solid's centre and is perpendicular to the face.
fn outward(faces: &[Primitive], center: &Vec3) {
    for f in faces {
        if let Primitive::Face {
            points,
            normal: Some(n),
            ..
        } = f
        {
            let c = points.iter().fold(Vec3::zeros(), |a, b| a + b) / points.len() as Real;
            assert!(n.dot(&(c - center)) > 0.0, "inward normal {n:?}");
            assert!((n.norm() - 1.0).abs() < 1e-9);
            for p in points {
                assert!(n.dot(&(p - c)).abs() < 1e-9, "normal not perpendicular");
            }
            // The winding agrees with the normal (counter-clockwise seen from outside).
            let w = (points[1] - points[0]).cross(&(points[2] - points[0]));
            assert!(w.dot(n) > 0.0, "winding against the normal");
        }
    }
}

#[test]
fn boxes_and_prisms_have_outward_faces() {
    let pose = pfg::math::pose_from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -0.3, 1.1]);
    let faces = scene::box_faces(&pose, &Vec3::new(0.6, 0.2, 0.1), Rgb(1, 2, 3));
    assert_eq!(faces.len(), 6);
    outward(&faces, &pose.translation.vector);
    let faces = scene::prism_faces(&pose, 0.05, 0.3, 10, Rgb(1, 2, 3));
    assert_eq!(faces.len(), 12);
    outward(&faces, &pose.translation.vector);
    // A camera sees at most three faces of a box: the rest are culled as back faces.
    let c = cam();
    let box_at_origin =
        scene::box_faces(&Pose::identity(), &Vec3::new(0.4, 0.4, 0.4), Rgb(9, 9, 9));
    let front = box_at_origin
        .iter()
        .filter(|f| match f {
            Primitive::Face {
                points,
                normal: Some(n),
                ..
            } => n.dot(&(points[0] - c.eye)) < 0.0,
            _ => false,
        })
        .count();
    assert_eq!(front, 1, "head-on, only the −x face is visible");
}

#[test]
fn a_gif_of_an_env_decodes_to_its_frames_with_the_robot_in_view() {
    let mut env = LocoManip::new(Default::default(), 1).unwrap();
    env.reset(3).unwrap();
    let dir = std::env::temp_dir().join(format!("pfg_render_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("walk.gif");
    let view = View {
        size: (160, 120),
        ..Default::default()
    };
    let mut gif = GifWriter::create(&path, view.size, 80).unwrap();
    let n = env.spec().actions;
    let mut arm_wave = vec![0.0f32; n];
    for k in 0..6 {
        // Move the arm between frames so consecutive frames differ.
        arm_wave[n - 5] = if k % 2 == 0 { 0.8 } else { -0.8 };
        for _ in 0..4 {
            env.step(&arm_wave).unwrap();
        }
        let scene = env_scene(&env, 0);
        assert!(!scene.solids.is_empty() && !scene.overlay.is_empty());
        gif.frame(&follow_camera(&env, 0, &view), &scene).unwrap();
    }
    assert!(!path.exists(), "the GIF appears only when finished");
    assert_eq!(gif.finish().unwrap(), 6);
    // Decode: 6 frames of the requested size, 80 ms each, the trunk colour near the centre
    // (the camera follows the trunk), and frames that are not all the same.
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = options
        .read_info(std::fs::File::open(&path).unwrap())
        .unwrap();
    let mut frames = Vec::new();
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), (160, 120));
        assert_eq!(f.delay, 8);
        frames.push(f.buffer.to_vec());
    }
    assert_eq!(frames.len(), 6);
    let trunk = pfg::render::scene::TRUNK;
    let near_trunk = |px: &[u8]| {
        let d = |a: u8, b: u8| (a as i32 - b as i32).abs();
        d(px[0], trunk.0) + d(px[1], trunk.1) + d(px[2], trunk.2) < 90
    };
    let central = |f: &[u8]| {
        (40..80)
            .flat_map(|y| (50..110).map(move |x| (y * 160 + x) * 4))
            .filter(|&i| near_trunk(&f[i..i + 4]))
            .count()
    };
    for f in &frames {
        assert!(
            central(f) > 50,
            "trunk-coloured pixels in the centre: {}",
            central(f)
        );
    }
    assert!(frames.windows(2).any(|w| w[0] != w[1]), "the arm moved");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_gif_sizes_are_errors() {
    let p = std::env::temp_dir().join("pfg_bad.gif");
    let e = GifWriter::create(&p, (0, 10), 50)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("size"), "{e}");
}

#[test]
fn an_unfinished_gif_leaves_no_file_and_degenerate_faces_draw_nothing() {
    let dir = std::env::temp_dir().join(format!("pfg_render_tmp_{}", std::process::id()));
    let path = dir.join("half.gif");
    {
        let mut g = GifWriter::create(&path, (32, 24), 50).unwrap();
        let scene = pfg::render::Scene {
            solids: vec![Primitive::Face {
                points: vec![],
                normal: Some(Vec3::z()),
                color: Rgb(1, 2, 3),
            }],
            ..Default::default()
        };
        g.frame(&cam(), &scene).unwrap();
        // Dropped without finish (as after an error part-way).
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    assert!(!path.exists() && !std::path::Path::new(&tmp).exists());
    std::fs::remove_dir_all(&dir).ok();
}
