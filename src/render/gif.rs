//! Animated GIFs of scenes (plotters' GIF backend), written to `<path>.tmp` and renamed into
//! place when finished, so a reader never sees a half-written file.

use super::camera::Camera;
use super::raster::draw_scene;
use super::scene::Scene;
use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A GIF being written, one [`GifWriter::frame`] at a time.
pub struct GifWriter {
    area: Option<DrawingArea<BitMapBackend<'static>, Shift>>,
    tmp: PathBuf,
    path: PathBuf,
    frames: usize,
}

fn err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::InvalidArgument {
        what: format!("GIF {}", path.display()),
        message: e.to_string(),
    }
}

impl GifWriter {
    /// Starts a `width × height` GIF at `path` showing each frame for `frame_delay_ms`
    /// (rounded to GIF's 10 ms units), looping forever.
    pub fn create(path: &Path, (width, height): (u32, u32), frame_delay_ms: u32) -> Result<Self> {
        if width == 0 || height == 0 || width > 4096 || height > 4096 {
            return Err(err(
                path,
                format!("size {width} × {height}: needs 1 to 4096 pixels each way"),
            ));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let backend = BitMapBackend::gif(tmp.clone(), (width, height), frame_delay_ms)
            .map_err(|e| err(path, e))?;
        Ok(GifWriter {
            area: Some(backend.into_drawing_area()),
            tmp,
            path: path.to_path_buf(),
            frames: 0,
        })
    }

    /// Draws `scene` seen by `camera` as the next frame.
    pub fn frame(&mut self, camera: &Camera, scene: &Scene) -> Result<()> {
        let area = self
            .area
            .as_ref()
            .ok_or_else(|| err(&self.path, "already finished"))?;
        draw_scene(area, camera, scene)?;
        area.present().map_err(|e| err(&self.path, e))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Closes the file and moves it to its path; returns the number of frames.
    pub fn finish(mut self) -> Result<usize> {
        // Dropping the drawing area flushes and closes the encoder.
        drop(self.area.take());
        std::fs::rename(&self.tmp, &self.path).map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.frames)
    }
}

impl Drop for GifWriter {
    /// An unfinished GIF (an error part-way, or no [`GifWriter::finish`]) leaves no file:
    /// its `<path>.tmp` is removed.
    fn drop(&mut self) {
        if self.area.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Draws one scene to a PNG (for looking at single frames).
pub fn write_png(path: &Path, camera: &Camera, scene: &Scene) -> Result<()> {
    let area = BitMapBackend::new(path, (camera.width, camera.height)).into_drawing_area();
    draw_scene(&area, camera, scene)?;
    area.present().map_err(|e| err(path, e))
}
