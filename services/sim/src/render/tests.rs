//! Rendering tests against independently computed references (the forward projection of
//! Eq. B.6 with Eq. B.4, the pinhole extent of a panel, hand-computed lighting).

use std::sync::Arc;

use nalgebra::Vector3;

use super::*;

fn grass() -> Texture {
    Texture::from_path(&asset_dir().join("grass.png")).expect("assets/grass.png")
}

/// Ambient-only white light: radiance = albedo exactly.
fn unit_light() -> Lighting {
    Lighting { ambient: 1.0, diffuse: 0.0, to_sun: Vector3::new(0.0, 0.0, -1.0) }
}

fn ground_scene(tex: &Texture, m_per_px: f64) -> Scene {
    let mut s = Scene::new(GroundLayer { texture: Arc::new(MipTexture::new(tex)), m_per_px, origin_ne: [0.0, 0.0], z: 0.0 });
    s.lighting = unit_light();
    s
}

fn render_down(cfg: &CameraConfig, scene: Scene, pose: &CameraPose) -> Vec<u8> {
    let mut cam = DownCamera::new(cfg, Arc::new(scene)).unwrap();
    let mut out = vec![0u8; cam.frame_len(cam.min_stride())];
    let stride = cam.min_stride();
    cam.render(pose, &mut out, stride).unwrap();
    out
}

fn bilinear(img: &[u8], w: usize, u: f64, v: f64) -> f64 {
    let (u0, v0) = (u.floor() as usize, v.floor() as usize);
    let (a, b) = (u - u0 as f64, v - v0 as f64);
    let p = |x: usize, y: usize| img[y * w + x] as f64;
    (1.0 - b) * ((1.0 - a) * p(u0, v0) + a * p(u0 + 1, v0)) + b * ((1.0 - a) * p(u0, v0 + 1) + a * p(u0 + 1, v0 + 1))
}

#[test]
fn straight_down_one_texel_per_pixel_reproduces_the_texture() {
    // Camera straight down at h = 2 m, no distortion, no noise; the ground laid at
    // s = h / f m per texel, so one texel is one pixel and image (u, v) sees texel
    // (c0 + u, r0 + v) when the camera is above texel (c0 + cx, r0 + cy) (Eq. B.2 / B.5).
    let tex = grass();
    let cfg = CameraConfig::ideal(64, 48, 70.0);
    let k = cfg.intrinsics().unwrap();
    let h = 2.0;
    let s = h / k.fx;
    let (c0, r0) = (100.0, 200.0);
    let pose = CameraPose::looking_down(Vector3::new(-(r0 + k.cy) * s, (c0 + k.cx) * s, -h), 0.0);
    let img = render_down(&cfg, ground_scene(&tex, s), &pose);
    let mut worst = 0;
    for v in 0..48 {
        for u in 0..64 {
            let t = tex.gray[(200 + v) * tex.width + 100 + u] as i32;
            worst = worst.max((img[v * 64 + u] as i32 - t).abs());
        }
    }
    assert!(worst <= 1, "worst difference {worst} gray levels");
}

/// Mean absolute difference between texel values and the rendered image sampled where
/// Eq. B.6 (+ B.4) projects each texel centre, with the sampling point shifted by `du, dv`.
fn warp_error(img: &[u8], cam: &PinholeCamera, pose: &CameraPose, tex: &Texture, s: f64, du: f64, dv: f64) -> f64 {
    let (w, h) = (cam.intrinsics.width as usize, cam.intrinsics.height as usize);
    let (mut sum, mut n) = (0.0, 0);
    for row in 0..tex.height {
        for col in 0..tex.width {
            let q = Vector3::new(-(row as f64) * s, col as f64 * s, 0.0);
            if let Some((u, v)) = cam.project_world(pose, &q) {
                let (u, v) = (u + du, v + dv);
                if u >= 3.0 && v >= 3.0 && u < w as f64 - 4.0 && v < h as f64 - 4.0 {
                    sum += (bilinear(img, w, u, v) - tex.gray[row * tex.width + col] as f64).abs();
                    n += 1;
                }
            }
        }
    }
    assert!(n > 500, "only {n} texels in view");
    sum / n as f64
}

#[test]
fn rotated_tilted_distorted_frame_matches_forward_projected_texels_within_a_pixel() {
    // Independent reference: project texel centres into the image (Eq. B.5, B.4, B.2) and
    // compare with the renderer (which goes the other way: undistortion table + inverse
    // homography). The match must be best at zero offset: any 1-pixel shift is worse.
    let tex = grass();
    let mut cfg = CameraConfig::ideal(96, 72, 70.0);
    cfg.distortion = Distortion { k1: -0.2, k2: 0.04, p1: 1e-3, p2: -5e-4, k3: 0.0 };
    // 0.037 m per texel: about 1.7 pixels per texel at 1.5 m, so single texels are visible.
    let s = 0.037;
    let scene = ground_scene(&tex, s);
    let body = BodyPose::from_euler(Vector3::new(-0.9, 1.0, -1.5), 0.08, -0.12, 0.52);
    let mut cam = DownCamera::new(&cfg, Arc::new(scene)).unwrap();
    let pose = cam.camera_pose(&body);
    let mut img = vec![0u8; 96 * 72];
    cam.render(&pose, &mut img, 96).unwrap();
    let model = *cam.model();
    let e0 = warp_error(&img, &model, &pose, &tex, s, 0.0, 0.0);
    for (du, dv) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
        let e = warp_error(&img, &model, &pose, &tex, s, du, dv);
        assert!(e0 < 0.7 * e, "offset ({du},{dv}): {e} vs {e0} at zero");
    }
    // Interpolating an interpolated image: a few gray levels on grass.
    assert!(e0 < 8.0, "mean error {e0}");
}

#[test]
fn frontal_panel_covers_the_pinhole_extent() {
    // 1 m x 2 m panel 5 m ahead, camera 1 m up: columns cx ± f 0.5/5, rows from
    // cy + f (-1)/5 to cy + f (1)/5 (Eq. B.2).
    let dark = Texture::from_gray(4, 4, vec![30; 16]).unwrap();
    let mut scene = ground_scene(&dark, 0.01);
    scene.background = Background::Flat([0, 0, 0]);
    scene.obstacles.push(Obstacle::panel(Vector3::new(5.0, 0.0, 0.0), 0.0, 1.0, 2.0, Surface::Flat { rgb: [250, 250, 250] }));
    let cfg = CameraConfig::ideal(64, 48, 60.0);
    let k = cfg.intrinsics().unwrap();
    let mut cam = FrontCamera::new(&cfg, Arc::new(scene)).unwrap();
    let mut img = vec![0u8; 64 * 48];
    let stats = cam.render(&CameraPose::looking_forward(Vector3::new(0.0, 0.0, -1.0), 0.0), &mut img, 64).unwrap();
    assert_eq!(stats.obstacles_in_view, 1);
    let (u_lo, u_hi) = (k.cx - k.fx * 0.1, k.cx + k.fx * 0.1);
    let (v_lo, v_hi) = (k.cy - k.fy * 0.2, k.cy + k.fy * 0.2);
    for v in 0..48 {
        for u in 0..64 {
            let inside = (u as f64) > u_lo && (u as f64) < u_hi && (v as f64) > v_lo && (v as f64) < v_hi;
            let p = img[v * 64 + u];
            assert_eq!(p == 250, inside, "pixel ({u},{v}) = {p}, expected inside = {inside}");
        }
    }
    // Below the panel: ground (30), above the horizon: background (0).
    assert_eq!(img[47 * 64 + 5], 30);
    assert_eq!(img[2 * 64 + 5], 0);
}

#[test]
fn textureless_wall_is_constant_with_the_lambert_level() {
    let dark = Texture::from_gray(4, 4, vec![30; 16]).unwrap();
    let mut scene = ground_scene(&dark, 0.01);
    scene.lighting = Lighting::outdoor();
    // 40 m x 20 m wall 2 m ahead (fills a 60° view from 1 m), facing south (yaw 0).
    scene.obstacles.push(Obstacle::panel(Vector3::new(2.0, 0.0, 0.0), 0.0, 40.0, 20.0, Surface::Flat { rgb: [170, 170, 165] }));
    let scene = Arc::new(scene);
    let l = Lighting::outdoor();
    let factor = l.factor(&Vector3::new(-1.0, 0.0, 0.0));
    let expected = texture::luma(170, 170, 165) as f64 * ((factor * 256.0) as u32) as f64 / 256.0;
    let pose = CameraPose::looking_forward(Vector3::new(0.0, 0.0, -1.0), 0.0);

    let mut cam = FrontCamera::new(&CameraConfig::ideal(48, 32, 60.0), scene.clone()).unwrap();
    let mut img = vec![0u8; 48 * 32];
    cam.render(&pose, &mut img, 48).unwrap();
    let (lo, hi) = (*img.iter().min().unwrap(), *img.iter().max().unwrap());
    assert!(hi - lo <= 1 && (lo as f64 - expected).abs() <= 1.0, "{lo}..{hi}, expected {expected}");

    // With the default sensor (noise, vignetting, gradient) it stays near-constant.
    let mut cfg = CameraConfig::ideal(48, 32, 60.0);
    cfg.photometric = PhotometricConfig { vignetting: 0.0, ..PhotometricConfig::default() };
    let mut cam = FrontCamera::new(&cfg, scene).unwrap();
    cam.render(&pose, &mut img, 48).unwrap();
    let n = img.len() as f64;
    let mean = img.iter().map(|v| *v as f64).sum::<f64>() / n;
    let sd = (img.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!((mean - expected).abs() < 3.0 && sd < 4.0, "mean {mean} sd {sd}");
}

#[test]
fn rendering_is_deterministic_from_the_seed() {
    let tex = grass();
    let scene = Arc::new(ground_scene(&tex, 0.003));
    let pose = CameraPose::looking_down(Vector3::new(1.0, 2.0, -1.5), 0.3);
    let frames = |seed: u64| {
        let mut cfg = CameraConfig::down_default();
        cfg.width = 80;
        cfg.height = 60;
        cfg.seed = seed;
        let mut cam = DownCamera::new(&cfg, scene.clone()).unwrap();
        let mut a = vec![0u8; 80 * 60];
        let mut b = a.clone();
        cam.render(&pose, &mut a, 80).unwrap();
        cam.render(&pose, &mut b, 80).unwrap();
        (a, b)
    };
    let (a1, b1) = frames(5);
    let (a2, b2) = frames(5);
    let (a3, _) = frames(6);
    assert_eq!(a1, a2);
    assert_eq!(b1, b2);
    assert_ne!(a1, b1, "noise differs frame to frame");
    assert_ne!(a1, a3, "and seed to seed");
}

#[test]
fn stride_padding_is_untouched_and_bad_buffers_are_errors() {
    let tex = grass();
    let scene = Arc::new(ground_scene(&tex, 0.003));
    let pose = CameraPose::looking_down(Vector3::new(0.0, 0.0, -1.0), 0.0);
    let cfg = CameraConfig::ideal(40, 30, 60.0);
    let mut cam = DownCamera::new(&cfg, scene.clone()).unwrap();
    let mut packed = vec![0u8; 40 * 30];
    cam.render(&pose, &mut packed, 40).unwrap();
    let mut padded = vec![0xAAu8; cam.frame_len(64)];
    cam.render(&pose, &mut padded, 64).unwrap();
    for v in 0..30 {
        assert_eq!(&padded[v * 64..v * 64 + 40], &packed[v * 40..v * 40 + 40]);
        if v < 29 {
            assert!(padded[v * 64 + 40..v * 64 + 64].iter().all(|b| *b == 0xAA));
        }
    }
    assert!(matches!(cam.render(&pose, &mut packed, 39), Err(RenderError::BadBuffer(_))));
    assert!(matches!(cam.render(&pose, &mut packed[..100], 40), Err(RenderError::BadBuffer(_))));
}

#[test]
fn motion_blur_averages_sub_poses() {
    let tex = grass();
    let scene = Arc::new(ground_scene(&tex, 0.002));
    let mut cfg = CameraConfig::ideal(64, 48, 60.0);
    cfg.photometric.motion_blur_samples = 8;
    let mut blur = DownCamera::new(&cfg, scene.clone()).unwrap();
    let mut sharp = DownCamera::new(&CameraConfig::ideal(64, 48, 60.0), scene).unwrap();
    let p0 = CameraPose::looking_down(Vector3::new(0.0, 0.0, -1.0), 0.0);
    let p1 = CameraPose::looking_down(Vector3::new(0.0, 0.03, -1.0), 0.0); // 3 cm east
    let (mut a, mut b) = (vec![0u8; 64 * 48], vec![0u8; 64 * 48]);
    // Still camera: blur changes nothing (up to rounding of the average).
    blur.render(&p0, &mut a, 64).unwrap();
    sharp.render(&p0, &mut b, 64).unwrap();
    assert!(a.iter().zip(&b).all(|(x, y)| (*x as i32 - *y as i32).abs() <= 1));
    // Moving east: horizontal detail is smeared, vertical detail less so.
    blur.render_exposure(&p0, &p1, &mut a, 64).unwrap();
    sharp.render_exposure(&p0, &p1, &mut b, 64).unwrap();
    let hgrad = |img: &[u8]| -> f64 {
        let mut s = 0.0;
        for v in 0..48 {
            for u in 1..64 {
                s += (img[v * 64 + u] as f64 - img[v * 64 + u - 1] as f64).abs();
            }
        }
        s
    };
    assert!(hgrad(&a) < 0.8 * hgrad(&b), "{} vs {}", hgrad(&a), hgrad(&b));
}

#[test]
fn bgr_output_orders_channels_like_opencv() {
    let dark = Texture::from_gray(4, 4, vec![30; 16]).unwrap();
    let mut scene = ground_scene(&dark, 0.01);
    scene.obstacles.push(Obstacle::panel(Vector3::new(1.5, 0.0, 0.0), 0.0, 40.0, 20.0, Surface::Flat { rgb: [200, 50, 10] }));
    let mut cfg = CameraConfig::ideal(16, 12, 60.0);
    cfg.format = PixelFormat::Bgr8;
    let mut cam = FrontCamera::new(&cfg, Arc::new(scene)).unwrap();
    let mut img = vec![0u8; 16 * 12 * 3];
    cam.render(&CameraPose::looking_forward(Vector3::new(0.0, 0.0, -1.0), 0.0), &mut img, 48).unwrap();
    assert_eq!(&img[..3], &[10, 50, 200]);
    assert_eq!(&img[img.len() - 3..], &[10, 50, 200]);
}

#[test]
fn downward_camera_sees_a_box_it_flies_over() {
    let dark = Texture::from_gray(4, 4, vec![30; 16]).unwrap();
    let mut scene = ground_scene(&dark, 0.01);
    scene.lighting = Lighting::outdoor();
    scene.obstacles.push(Obstacle::cuboid(Vector3::zeros(), 0.0, 1.0, 1.0, 1.0, Surface::Flat { rgb: [200, 200, 200] }));
    let top = (200.0 * ((Lighting::outdoor().factor(&Vector3::new(0.0, 0.0, -1.0)) * 256.0) as u32) as f64 / 256.0).round() as u8;
    let cfg = CameraConfig::ideal(32, 24, 60.0);
    let mut cam = DownCamera::new(&cfg, Arc::new(scene)).unwrap();
    let mut img = vec![0u8; 32 * 24];
    let st = cam.render(&CameraPose::looking_down(Vector3::new(0.0, 0.0, -3.0), 0.0), &mut img, 32).unwrap();
    assert_eq!(st.obstacles_in_view, 1);
    // 1 m top at 2 m range: ± f 0.25 px around the centre is the box top.
    assert!((img[12 * 32 + 16] as i32 - top as i32).abs() <= 1, "{} vs {top}", img[12 * 32 + 16]);
    assert!((img[0] as i32 - 26).abs() <= 1, "ground at the corner: 30 x ground light");
}

#[test]
fn world_file_loads_every_obstacle_kind_and_renders() {
    let world = World::from_toml(
        r#"
        [ground]
        texture = "gravel.png"
        m_per_px = 0.003

        [[obstacles]]
        kind = "panel"
        width = 0.6
        height = 1.8
        position = [6.0, -1.0, 0.0]
        texture = "astronaut.png"

        [[obstacles]]
        kind = "box"
        length = 1.0
        width = 1.0
        height = 1.0
        position = [8.0, 1.5, 0.0]
        yaw_deg = 20
        texture = "coffee.png"

        [[obstacles]]
        kind = "pillar"
        radius = 0.3
        height = 3.0
        position = [10.0, 0.5, 0.0]
        texture = "brick.png"
        m_per_px = 0.004

        [[obstacles]]
        kind = "tree"
        height = 4.0
        trunk_radius = 0.15
        crown_radius = 1.2
        position = [14.0, -2.5, 0.0]
        texture = "grass.png"
        m_per_px = 0.005
        tint = [0.5, 0.9, 0.4]

        [[obstacles]]
        kind = "wall"
        width = 20.0
        height = 4.0
        position = [25.0, 0.0, 0.0]
        texture = "brick.png"
        m_per_px = 0.005

        [[obstacles]]
        kind = "textureless_wall"
        width = 10.0
        height = 4.0
        position = [20.0, 8.0, 0.0]
        yaw_deg = 90
        "#,
    )
    .unwrap();
    let scene = Arc::new(Scene::from_world(&world, &asset_dir()).unwrap());
    assert_eq!(scene.obstacles.len(), 6);
    let mut cfg = CameraConfig::front_default();
    cfg.width = 80;
    cfg.height = 60;
    cfg.format = PixelFormat::Bgr8;
    let mut cam = FrontCamera::new(&cfg, scene.clone()).unwrap();
    let mut img = vec![0u8; 80 * 60 * 3];
    let st = cam.render_body(&BodyPose::from_euler(Vector3::new(0.0, 0.0, -1.2), 0.0, 0.0, 0.0), &mut img, 240).unwrap();
    assert!(st.obstacles_in_view >= 5, "{st:?}");
    assert!(st.ray_cast_pixels > 0 && st.ray_cast_pixels < 80 * 60);
    // Looking the other way (south) nothing is in view.
    let st = cam.render_body(&BodyPose::from_euler(Vector3::new(0.0, 0.0, -1.2), 0.0, 0.0, std::f64::consts::PI), &mut img, 240).unwrap();
    assert_eq!(st.obstacles_in_view, 0);

    let mut bad = world.clone();
    bad.obstacles[0].texture = Some("missing.png".into());
    let err = Scene::from_world(&bad, &asset_dir()).unwrap_err();
    assert!(err.to_string().contains("missing.png"), "{err}");
    bad.obstacles[0].texture = None;
    bad.obstacles[0].shape = ShapeSpec::Panel { width: -1.0, height: 1.0 };
    assert!(matches!(Scene::from_world(&bad, &asset_dir()), Err(RenderError::InvalidConfig(_))));
}
