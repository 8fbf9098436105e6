//! The font of the figures' text: a system TrueType file registered once as plotters' `"sans-serif"`.

use super::*;
use std::path::PathBuf;
use std::sync::OnceLock;

pub(super) const CANDIDATES: &[&str] = &[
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

pub(super) fn font(
    size: u32,
    color: plotters::style::RGBColor,
) -> plotters::style::TextStyle<'static> {
    use plotters::style::{Color, IntoFont};
    ("sans-serif", size).into_font().color(&color.to_rgba())
}

/// The font of `size` px, or smaller (down to 11 px) until `text` fits the width of `area`.
pub(super) fn fitted(
    area: &Area<'_>,
    text: &str,
    size: u32,
) -> plotters::style::TextStyle<'static> {
    let width = area.dim_in_pixel().0.saturating_sub(16);
    let mut size = size;
    while size > 11
        && area
            .estimate_text_size(text, &font(size, INK))
            .is_ok_and(|(w, _)| w > width)
    {
        size -= 1;
    }
    font(size, INK)
}
