//! `vnav calibrate <folder-or-glob>... --board 9x6 --square 0.025 -o calib.yaml`: camera
//! intrinsics and distortion from chessboard views (Appendix B.2, `vnav_camera::calibration`),
//! written as OpenCV calibration YAML (`camera_matrix`, `distortion_coefficients`,
//! `image_width`, `image_height`, `rms_reprojection_error`, …): the format the simulator
//! writes for its cameras and VO reads.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vnav_camera::calibration::{Board, calibrate, load_images};

/// `vnav calibrate`: camera intrinsics and distortion from chessboard images (Appendix B.2),
/// as OpenCV YAML.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Image folders, globs (`shots/left*.jpg`) or files.
    #[arg(required = true)]
    pub images: Vec<String>,
    /// Inner corners COLSxROWS.
    #[arg(long, default_value = "9x6")]
    pub board: String,
    /// Square size (m).
    #[arg(long, default_value_t = 0.025)]
    pub square: f64,
    #[arg(short, long, default_value = "calib.yaml")]
    pub output: PathBuf,
}

pub fn main(a: &Args) -> Result<()> {
    run(&a.images, &a.board, a.square, &a.output)
}

pub fn run(inputs: &[String], board: &str, square_m: f64, output: &Path) -> Result<()> {
    let board = Board::parse(board, square_m)?;
    let images = load_images(inputs)?;
    println!("{} images, board {}x{} inner corners, {} m squares", images.len(), board.cols, board.rows, board.square_m);
    let r = calibrate(&images, &board)?;
    for (name, e) in &r.per_view {
        println!("  {name}: board found, RMS reprojection error {e:.3} px");
    }
    for name in &r.rejected {
        println!("  {name}: no {}x{} board found, skipped", board.cols, board.rows);
    }
    let c = &r.calibration;
    println!("camera matrix: fx {:.3} fy {:.3} cx {:.3} cy {:.3} ({}x{})", c.fx(), c.fy(), c.cx(), c.cy(), c.image_width, c.image_height);
    println!("distortion (k1 k2 p1 p2 k3): {:?}", c.distortion);
    if let Some([fx, fy, cx, cy]) = r.closed_form {
        println!("closed form (Eq. B.14-B.20, before refinement): fx {fx:.1} fy {fy:.1} cx {cx:.1} cy {cy:.1}");
    }
    println!("RMS reprojection error: {:.4} px over {} views", r.rms, r.per_view.len());
    if r.rms > 1.0 {
        println!("warning: an RMS error above 1 px suggests blurred views or a wrong --square / --board");
    }
    let yaml = c.to_opencv_yaml()?;
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(output, yaml).with_context(|| format!("writing {}", output.display()))?;
    println!("wrote {}", output.display());
    Ok(())
}
