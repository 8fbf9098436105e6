//! Rollouts as pictures: a small software renderer (pinhole camera, painter's algorithm,
//! Lambert shading) over plotters' bitmap and GIF backends.
//!
//! - [`Camera`]: world points to pixels; [`Camera::follow`] for a follow camera;
//! - [`scene`]: the primitives (robot collision shapes posed by the tree FK, ground, frames,
//!   paths, arrows) a frame is made of;
//! - [`draw_scene`]: rasterises a [`Scene`];
//! - [`GifWriter`]: an animated GIF frame by frame, renamed into place when finished;
//! - [`env_scene`]: one loco-manipulation env as a scene (robot, EE target frame, planned path,
//!   command arrow, tracking text); `pfg play --gif` uses it.

mod camera;
mod gif;
mod raster;
pub mod scene;
mod task;

pub use self::camera::{Camera, NEAR, Pixel};
pub use self::gif::{GifWriter, write_png};
pub use self::raster::draw_scene;
pub use self::scene::{Primitive, Rgb, Scene};
pub use self::task::{View, env_scene, follow_camera};
