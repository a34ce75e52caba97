//! `homing render`: one camera image of a world.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct RenderArgs {
    /// Pose x,z,phi_deg in the world frame (m, m, degrees).
    #[arg(long, allow_hyphen_values = true)]
    pose: String,
    /// World file (TOML); default the embedded world.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Output PNG (default render.png); an existing file is not overwritten.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Samples per pixel along each axis.
    #[arg(long, default_value_t = homing::render::DEFAULT_SUPERSAMPLING)]
    supersampling: usize,
}

/// `homing render`.
pub(crate) fn run_render(args: RenderArgs) -> Result<ExitCode, Failure> {
    let RenderArgs {
        pose,
        world,
        out,
        supersampling,
    } = args;
    let q = parse_pose(&pose).map_err(Failure::BadInput)?;
    homing::scenario::sections::check_supersampling(supersampling)
        .map_err(|e| Failure::BadInput(format!("--supersampling: {e}")))?;
    let world = match world {
        Some(p) => homing::render::World::load(&p).map_err(|e| Failure::BadInput(e.to_string()))?,
        None => homing::render::World::default_world(),
    };
    let out = out.unwrap_or_else(|| PathBuf::from("render.png"));
    if out.exists() {
        return Err(Failure::BadInput(format!(
            "--out '{}' exists: choose another file (nothing is overwritten)",
            out.display()
        )));
    }
    let opts = homing::render::RenderOptions {
        supersampling,
        ..Default::default()
    };
    let img = homing::render::render(&world, &q, &homing::Camera::seed(), &opts, &[]);
    img.save_png(&out).map_err(Failure::Other)?;
    println!("{}", out.display());
    Ok(ExitCode::SUCCESS)
}
