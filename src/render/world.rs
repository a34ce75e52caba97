//! World files (TOML): textured planar quads in the world (target-camera) frame, and the
//! embedded default world.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Deserialize;

use super::MipMap;
use crate::estimate::fit_homography;
use crate::vision::GrayImage;

/// Most quads a world may have.
pub const MAX_QUADS: usize = 256;

/// A textured planar convex quad.
#[derive(Debug, Clone, PartialEq)]
pub struct Quad {
    /// Name, for messages.
    pub name: String,
    /// Corners in the world frame, in order around the quad; the texture's corners (0, 0),
    /// (W, 0), (W, H), (0, H) go to them in that order.
    pub corners: [Vector3<f64>; 4],
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// nᵀX = offset on the quad's plane.
    pub offset: f64,
    /// In-plane axes (e1 along the first edge, e2 = n × e1).
    pub e1: Vector3<f64>,
    /// Second in-plane axis.
    pub e2: Vector3<f64>,
    /// Plane coordinates (along e1, e2 from corner 0) → texture texels, homogeneous.
    pub plane_to_texture: Matrix3<f64>,
    /// The texture (shared by the quads that use the same file).
    pub texture: std::sync::Arc<MipMap>,
}

/// Why a world cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// Cannot read the world file.
    #[error("world '{source_name}': cannot read: {cause}")]
    Read {
        /// The file.
        source_name: String,
        /// Why.
        cause: String,
    },
    /// Not valid TOML or not the schema (unknown keys, missing values).
    #[error("world '{source_name}': {cause}")]
    Parse {
        /// The file.
        source_name: String,
        /// The parser's message.
        cause: String,
    },
    /// A quad is unusable.
    #[error("world '{source_name}': quad {index} ('{name}'): {cause}")]
    BadQuad {
        /// The file.
        source_name: String,
        /// 1-based index.
        index: usize,
        /// Its name.
        name: String,
        /// Why.
        cause: String,
    },
    /// A value is out of range.
    #[error("world '{source_name}': key `{key}`: {cause}")]
    Invalid {
        /// The file.
        source_name: String,
        /// The key.
        key: String,
        /// Why.
        cause: String,
    },
}

/// A scene: quads and a background gray level.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Gray level where no quad is seen.
    pub background: f32,
    /// The quads.
    pub quads: Vec<Quad>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    background: Option<f32>,
    #[serde(default)]
    quad: Vec<QuadFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct QuadFile {
    name: Option<String>,
    corners: [[f64; 3]; 4],
    texture: Option<String>,
    gray: Option<f32>,
}

const DEFAULT_WORLD: &str = include_str!("../../assets/world/default.toml");
const DEFAULT_TEXTURES: &[(&str, &[u8])] = &[
    (
        "camera.png",
        include_bytes!("../../assets/world/camera.png"),
    ),
    (
        "coffee.png",
        include_bytes!("../../assets/world/coffee.png"),
    ),
    (
        "gravel.png",
        include_bytes!("../../assets/world/gravel.png"),
    ),
    (
        "rocket.jpg",
        include_bytes!("../../assets/world/rocket.jpg"),
    ),
    (
        "chelsea.png",
        include_bytes!("../../assets/world/chelsea.png"),
    ),
];

/// Where textures come from.
enum Textures<'a> {
    Embedded,
    Folder(&'a Path),
}

impl World {
    /// The embedded default world (`assets/world/default.toml`).
    pub fn default_world() -> World {
        World::parse(DEFAULT_WORLD, "default", Textures::Embedded)
            .expect("the embedded default world is valid")
    }

    /// Reads a world file; texture paths are relative to its folder.
    pub fn load(path: &Path) -> Result<World, WorldError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::Read {
            source_name: name.clone(),
            cause: e.to_string(),
        })?;
        let dir = path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        World::parse(&text, &name, Textures::Folder(&dir))
    }

    /// Parses world TOML with textures relative to `dir`.
    pub fn from_toml_str(text: &str, source_name: &str, dir: &Path) -> Result<World, WorldError> {
        World::parse(text, source_name, Textures::Folder(dir))
    }

    fn parse(text: &str, source_name: &str, textures: Textures) -> Result<World, WorldError> {
        let f: WorldFile = toml::from_str(text).map_err(|e| WorldError::Parse {
            source_name: source_name.into(),
            cause: e.to_string().trim_end().to_string(),
        })?;
        let background = f.background.unwrap_or(0.35);
        if !(0.0..=1.0).contains(&background) {
            return Err(WorldError::Invalid {
                source_name: source_name.into(),
                key: "background".into(),
                cause: format!("must be a gray level in [0, 1], got {background}"),
            });
        }
        if f.quad.is_empty() {
            return Err(WorldError::Invalid {
                source_name: source_name.into(),
                key: "quad".into(),
                cause: "the world has no [[quad]]".into(),
            });
        }
        if f.quad.len() > MAX_QUADS {
            return Err(WorldError::Invalid {
                source_name: source_name.into(),
                key: "quad".into(),
                cause: format!(
                    "{} quads, more than the {MAX_QUADS} the renderer takes (its time grows with each)",
                    f.quad.len()
                ),
            });
        }
        // Each texture file is decoded (and mip-mapped) once, however many quads use it.
        let mut decoded: std::collections::HashMap<String, std::sync::Arc<MipMap>> =
            std::collections::HashMap::new();
        let mut quads = Vec::with_capacity(f.quad.len());
        for (i, q) in f.quad.into_iter().enumerate() {
            let name = q.name.clone().unwrap_or_else(|| format!("quad {}", i + 1));
            let bad = |cause: String| WorldError::BadQuad {
                source_name: source_name.into(),
                index: i + 1,
                name: name.clone(),
                cause,
            };
            let texture = match (&q.texture, q.gray) {
                (Some(_), Some(_)) => {
                    return Err(bad("give either `texture` or `gray`, not both".into()))
                }
                (None, None) => {
                    return Err(bad(
                        "needs a `texture` (image file) or a `gray` level".into()
                    ))
                }
                (None, Some(g)) => {
                    if !(0.0..=1.0).contains(&g) {
                        return Err(bad(format!("gray must be in [0, 1], got {g}")));
                    }
                    std::sync::Arc::new(MipMap::new(GrayImage::filled(16, 16, g)))
                }
                (Some(t), None) if decoded.contains_key(t) => decoded[t].clone(),
                (Some(t), None) => match &textures {
                    Textures::Embedded => {
                        let bytes = DEFAULT_TEXTURES
                            .iter()
                            .find(|(n, _)| n == t)
                            .map(|(_, b)| *b)
                            .ok_or_else(|| bad(format!("no embedded texture '{t}'")))?;
                        let m = std::sync::Arc::new(MipMap::new(
                            GrayImage::decode(bytes, t).map_err(|e| bad(e.to_string()))?,
                        ));
                        decoded.insert(t.clone(), m.clone());
                        m
                    }
                    Textures::Folder(dir) => {
                        let p = dir.join(t);
                        if !p.exists() {
                            return Err(bad(format!("texture '{}' does not exist", p.display())));
                        }
                        let m = std::sync::Arc::new(MipMap::new(
                            GrayImage::load(&p).map_err(|e| bad(e.to_string()))?,
                        ));
                        decoded.insert(t.clone(), m.clone());
                        m
                    }
                },
            };
            quads.push(Quad::with_texture(&name, q.corners, texture).map_err(bad)?);
        }
        Ok(World { background, quads })
    }
}

impl Quad {
    /// A quad from its corners and texture; an error for non-finite, degenerate, non-planar or
    /// non-convex corners, or for a quad entirely behind the target camera (z ≤ 0).
    pub fn new(name: &str, corners: [[f64; 3]; 4], texture: GrayImage) -> Result<Quad, String> {
        Quad::with_texture(name, corners, std::sync::Arc::new(MipMap::new(texture)))
    }

    /// [`Quad::new`] with a texture already mip-mapped (and perhaps shared with other quads).
    pub fn with_texture(
        name: &str,
        corners: [[f64; 3]; 4],
        texture: std::sync::Arc<MipMap>,
    ) -> Result<Quad, String> {
        if corners.iter().flatten().any(|v| !v.is_finite()) {
            return Err("corners must be finite numbers".into());
        }
        let p: [Vector3<f64>; 4] = corners.map(Vector3::from);
        let size = (p[2] - p[0]).norm().max((p[3] - p[1]).norm());
        let n = (p[2] - p[0]).cross(&(p[3] - p[1]));
        if size < 1e-9 || n.norm() < 1e-9 * size * size {
            return Err("degenerate: its corners do not span an area".into());
        }
        let n = n.normalize();
        for c in &p {
            if (n.dot(&(c - p[0]))).abs() > 1e-6 * size {
                return Err("its corners are not on one plane".into());
            }
        }
        // Convex, in order: every turn has the same sign about n.
        let turns: Vec<f64> = (0..4)
            .map(|i| n.dot(&(p[(i + 1) % 4] - p[i]).cross(&(p[(i + 2) % 4] - p[(i + 1) % 4]))))
            .collect();
        if !(turns.iter().all(|&t| t > 0.0) || turns.iter().all(|&t| t < 0.0)) {
            return Err("its corners are not a convex quadrilateral in order".into());
        }
        if p.iter().all(|c| c.z <= 0.0) {
            return Err("it is entirely behind the target camera (z ≤ 0): it can never be seen from the goal side".into());
        }
        let e1 = (p[1] - p[0]).normalize();
        let e2 = n.cross(&e1);
        let (w, h) = (texture.width() as f64, texture.height() as f64);
        let c: Vec<(Vector2<f64>, Vector2<f64>)> = p
            .iter()
            .zip([(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)])
            .map(|(x, (tx, ty))| {
                let d = x - p[0];
                (Vector2::new(e1.dot(&d), e2.dot(&d)), Vector2::new(tx, ty))
            })
            .collect();
        let plane_to_texture = fit_homography(&c).ok_or("cannot map the texture onto it")?;
        Ok(Quad {
            name: name.to_string(),
            corners: p,
            normal: n,
            offset: n.dot(&p[0]),
            e1,
            e2,
            plane_to_texture,
            texture,
        })
    }
}
