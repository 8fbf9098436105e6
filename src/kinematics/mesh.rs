//! Mesh collisions: finding a `<mesh filename>` on disk (`package://` and relative paths) and
//! turning each mesh into something the simulator collides with.
//!
//! A URDF names its collision meshes as `package://<package>/<path>` or as a path relative to
//! the URDF file. [`MeshResolver`] looks for the file, in order:
//!
//! 1. a plain path as written (absolute), else relative to the URDF's folder;
//! 2. for `package://<package>/<rest>` and every package folder `P` (the configured ones,
//!    then the URDF's folder and its parent): `P/<package>/<rest>`, then `P/<rest>`, then every
//!    shorter tail of `<rest>` under `P` (so a description copied out of its ROS package, e.g.
//!    `robots/go2/collisions/foot_convex.stl` for
//!    `package://example-robot-data/robots/go2_description/collisions/foot_convex.stl`, is
//!    found from its own folder).
//!
//! [`RobotModel::with_resolved_meshes`] reads every found file (STL, COLLADA or OBJ, through the
//! `mesh-loader` crate), applies the `<mesh scale>`, and replaces the mesh by the vertex set's
//! convex hull ([`Shape::ConvexHull`], built by parry when the world is made) — or, on a foot
//! link, by the sphere that bounds it ([`bounding_sphere`]): the simulator's contact model needs
//! one sphere per foot. A file not found is an error naming every such link and file, unless
//! [`MissingMeshes::Drop`] asks to leave those collisions out and report them.

use super::model::{Collision, Link, RobotModel, Shape};
use crate::error::{Error, Result};
use crate::math::{Pose, Real, Vec3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What to do with a collision mesh whose file is not found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissingMeshes {
    /// Stop with an error naming every link and file not found (the default).
    #[default]
    Error,
    /// Leave those collisions out; the dropped list is returned (and a training run keeps it
    /// in its folder).
    Drop,
}

/// A collision mesh left out because its file was not found.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DroppedMesh {
    /// The link the collision belongs to.
    pub link: String,
    /// The file name as the description writes it.
    pub filename: String,
}

/// What [`RobotModel::with_resolved_meshes`] did, mesh by mesh.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshReport {
    /// Meshes loaded as convex hulls: `(link, file found)`.
    pub hulls: Vec<(String, PathBuf)>,
    /// Foot meshes replaced by their bounding spheres: `(link, radius [m])`.
    pub foot_spheres: Vec<(String, Real)>,
    /// Meshes whose file was not found (only with [`MissingMeshes::Drop`]).
    pub dropped: Vec<DroppedMesh>,
}

/// Where mesh files are looked for (see the module docs for the order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshResolver {
    /// The folder of the URDF file (relative meshes are read from here).
    pub urdf_dir: PathBuf,
    /// Folders `package://` names are resolved against, tried first, in order.
    pub package_dirs: Vec<PathBuf>,
}

impl MeshResolver {
    /// A resolver for the URDF at `urdf` with the extra package folders `package_dirs`.
    pub fn for_urdf(urdf: &Path, package_dirs: &[PathBuf]) -> Self {
        MeshResolver {
            urdf_dir: urdf.parent().map(Path::to_path_buf).unwrap_or_default(),
            package_dirs: package_dirs.to_vec(),
        }
    }

    /// The file `filename` names, if one exists (see the module docs for the search order).
    pub fn resolve(&self, filename: &str) -> Option<PathBuf> {
        let found = |p: PathBuf| p.is_file().then_some(p);
        let Some(url) = filename.strip_prefix("package://") else {
            let plain = filename.strip_prefix("file://").unwrap_or(filename);
            let p = Path::new(plain);
            return if p.is_absolute() {
                found(p.to_path_buf())
            } else {
                found(self.urdf_dir.join(p))
            };
        };
        let (package, rest) = url.split_once('/')?;
        let parts: Vec<&str> = rest.split('/').filter(|s| !s.is_empty()).collect();
        let mut roots = self.package_dirs.clone();
        roots.push(self.urdf_dir.clone());
        if let Some(parent) = self.urdf_dir.parent() {
            roots.push(parent.to_path_buf());
        }
        for root in &roots {
            if let Some(p) = found(root.join(package).join(rest)) {
                return Some(p);
            }
            for skip in 0..parts.len() {
                let tail: PathBuf = parts[skip..].iter().collect();
                if let Some(p) = found(root.join(tail)) {
                    return Some(p);
                }
            }
        }
        None
    }
}

/// The vertices of every mesh in the file at `path` (STL, COLLADA `.dae` or OBJ), times
/// `scale` per axis, in the file's frame \[m\].
pub fn load_mesh_vertices(path: &Path, scale: &Vec3) -> Result<Vec<Vec3>> {
    let scene = mesh_loader::Loader::default()
        .load(path)
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
    let points: Vec<Vec3> = scene
        .meshes
        .iter()
        .flat_map(|m| m.vertices.iter())
        .map(|v| {
            Vec3::new(
                v[0] as Real * scale.x,
                v[1] as Real * scale.y,
                v[2] as Real * scale.z,
            )
        })
        .collect();
    if points.len() < 4 || points.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(Error::Shape {
            what: format!("vertices of mesh '{}'", path.display()),
            expected: "at least 4, all finite (a convex hull)".into(),
            got: format!("{} vertices", points.len()),
        });
    }
    Ok(points)
}

/// The axis-aligned box that holds every point: its centre and full side lengths \[m\]
/// (how the planner's trunk obstacles and the renderer draw a [`Shape::ConvexHull`]).
pub fn bounding_box(points: &[Vec3]) -> (Vec3, Vec3) {
    let mut lo = Vec3::repeat(Real::INFINITY);
    let mut hi = Vec3::repeat(Real::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    ((lo + hi) / 2.0, hi - lo)
}

/// A sphere that holds every point: centred on the points' bounding box, with the largest
/// distance from there as its radius. For the round foot meshes of quadrupeds (the Go2's
/// `foot_convex.stl`) it is within a few per cent of the smallest enclosing sphere.
pub fn bounding_sphere(points: &[Vec3]) -> (Vec3, Real) {
    let (center, _) = bounding_box(points);
    let radius = points
        .iter()
        .map(|p| (p - center).norm())
        .fold(0.0, Real::max);
    (center, radius)
}

impl RobotModel {
    /// The model with every mesh collision replaced: by its convex hull, or on the links named
    /// in `feet` by its bounding sphere; files are found by `resolver`. A mesh whose file is not
    /// found is an error naming each such link and file, or with [`MissingMeshes::Drop`] is left
    /// out and listed in the report. A file found but unreadable is always an error.
    pub fn with_resolved_meshes(
        &self,
        resolver: &MeshResolver,
        missing: MissingMeshes,
        feet: &[String],
    ) -> Result<(RobotModel, MeshReport)> {
        let mut report = MeshReport::default();
        let mut links: Vec<Link> = Vec::with_capacity(self.links().len());
        for link in self.links() {
            let mut collisions = Vec::with_capacity(link.collisions.len());
            for c in &link.collisions {
                let Shape::Mesh { filename, scale } = &c.shape else {
                    collisions.push(c.clone());
                    continue;
                };
                let Some(path) = resolver.resolve(filename) else {
                    report.dropped.push(DroppedMesh {
                        link: link.name.clone(),
                        filename: filename.clone(),
                    });
                    continue;
                };
                let points = load_mesh_vertices(&path, scale)?;
                if feet.contains(&link.name) {
                    let (center, radius) = bounding_sphere(&points);
                    let origin = c.origin * Pose::translation(center.x, center.y, center.z);
                    collisions.push(Collision {
                        origin,
                        shape: Shape::Sphere { radius },
                    });
                    report.foot_spheres.push((link.name.clone(), radius));
                } else {
                    collisions.push(Collision {
                        origin: c.origin,
                        shape: Shape::ConvexHull { points },
                    });
                    report.hulls.push((link.name.clone(), path));
                }
            }
            links.push(Link {
                name: link.name.clone(),
                inertial: link.inertial.clone(),
                collisions,
            });
        }
        if missing == MissingMeshes::Error && !report.dropped.is_empty() {
            let list: Vec<String> = report
                .dropped
                .iter()
                .map(|d| format!("link '{}': '{}'", d.link, d.filename))
                .collect();
            return Err(Error::InvalidModel {
                model: self.name().to_string(),
                message: format!(
                    "{} collision mesh file(s) not found (looked under {} and the package \
                     folders {:?}): {}; add the folder holding them to robot.package_dirs, or set \
                     robot.missing_meshes = \"drop\" to leave them out",
                    list.len(),
                    resolver.urdf_dir.display(),
                    resolver.package_dirs,
                    list.join(", ")
                ),
            });
        }
        let model = RobotModel::new(self.name(), links, self.joints().to_vec())?;
        Ok((model, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bounding_sphere_of_a_cube_is_centred_with_the_half_diagonal() {
        let mut pts = Vec::new();
        for x in [1.0, 3.0] {
            for y in [-1.0, 1.0] {
                for z in [0.0, 2.0] {
                    pts.push(Vec3::new(x, y, z));
                }
            }
        }
        let (c, r) = bounding_sphere(&pts);
        assert!((c - Vec3::new(2.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((r - 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn package_urls_resolve_through_shorter_tails_and_missing_files_do_not() {
        let dir = std::env::temp_dir().join(format!("pfg_mesh_resolve_{}", std::process::id()));
        let sub = dir.join("robot").join("collisions");
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(sub.join("foot.stl"), b"solid x\nendsolid x\n").unwrap();
        let r = MeshResolver::for_urdf(&dir.join("robot").join("r.urdf"), &[]);
        assert_eq!(
            r.resolve("package://pkg/robots/r_description/collisions/foot.stl"),
            Some(dir.join("robot").join("collisions").join("foot.stl"))
        );
        assert_eq!(
            r.resolve("collisions/foot.stl"),
            Some(dir.join("robot").join("collisions").join("foot.stl"))
        );
        assert_eq!(r.resolve("package://pkg/collisions/hand.stl"), None);
        // A configured package folder comes first, and `<dir>/<package>/<rest>` before a tail.
        let pkgs = dir.join("pkgs");
        let in_pkg = pkgs.join("pkg").join("collisions");
        std::fs::create_dir_all(&in_pkg).unwrap();
        std::fs::write(in_pkg.join("foot.stl"), b"solid x\nendsolid x\n").unwrap();
        let r2 = MeshResolver::for_urdf(&dir.join("robot").join("r.urdf"), &[pkgs]);
        assert_eq!(
            r2.resolve("package://pkg/collisions/foot.stl"),
            Some(in_pkg.join("foot.stl"))
        );
        assert_eq!(r.resolve("package://nopath"), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
