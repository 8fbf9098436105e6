//! Small helpers for the PNG figures the examples and the runner write (plotters, bitmap backend).
//!
//! Text needs a font: [`register_system_font`] loads a sans-serif TrueType file from the usual
//! system locations (DejaVu, Liberation, Noto) once per process. Without one, figures are still
//! written, with axes but without labels.

use std::path::PathBuf;
use std::sync::OnceLock;

const CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Registers the first system font found as plotters' `"sans-serif"`; returns its path, or
/// `None` (figures then carry no text). Set `PFG_FONT` to choose a file.
pub fn register_system_font() -> Option<PathBuf> {
    static FONT: OnceLock<Option<PathBuf>> = OnceLock::new();
    FONT.get_or_init(|| {
        let env = std::env::var_os("PFG_FONT").map(PathBuf::from);
        let paths = env.into_iter().chain(CANDIDATES.iter().map(PathBuf::from));
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    leaked,
                )
                .is_ok()
                {
                    return Some(p);
                }
            }
        }
        None
    })
    .clone()
}

/// Whether text can be drawn (a font was registered).
pub fn has_font() -> bool {
    register_system_font().is_some()
}
