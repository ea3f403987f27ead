//! Text of the figures: the embedded DejaVu Sans, measured and rasterised with `ab_glyph` and
//! blended on top of the shapes plotters drew.
//!
//! plotters 0.3.7 places each glyph with a vertical offset truncated towards zero, which lifts '.'
//! by a pixel ("1.99" read "1·99"), so labels are queued on a [`TextLayer`] while the shapes are
//! drawn and rasterised here afterwards. The font is also registered with plotters for any text
//! it draws itself.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, GlyphId, PxScale, ScaleFont};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::PlotError;

/// DejaVu Sans 2.37, see `assets/DejaVuSans-LICENSE.txt`.
static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Family name under which the embedded font is registered. plotters' own defaults (mesh labels)
/// ask for "sans-serif", so registering under that name covers every text we draw.
const FONT_FAMILY: &str = "sans-serif";

/// The embedded font, parsed once.
pub(super) fn face() -> Result<&'static FontRef<'static>, PlotError> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_TTF).ok())
        .as_ref()
        .ok_or(PlotError::Font)
}

/// Registers the embedded font with plotters once per process, so that any text plotters draws
/// itself (captions, mesh labels) uses it too instead of failing for lack of a font backend.
pub(super) fn register_plotters_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Text direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Rotation {
    /// Left to right.
    None,
    /// Bottom to top (y axis description).
    Ccw90,
}

/// One queued text item; `pos` is the anchor point in image pixels, `anchor` says which point of
/// the text's bounding box (after rotation) sits there.
#[derive(Clone)]
struct TextItem {
    text: String,
    size: f64,
    color: RGBColor,
    pos: (i32, i32),
    anchor: (HPos, VPos),
    rotation: Rotation,
}

/// Text measured and rasterised with ab_glyph directly, blended into the RGB buffer after the
/// shapes. (plotters 0.3.7's ab_glyph path truncates each glyph's vertical offset towards zero,
/// which lifts short glyphs such as '.' by a pixel: "1.99" reads "1·99" at small sizes.)
pub(super) struct TextLayer {
    face: &'static FontRef<'static>,
    items: Vec<TextItem>,
}

impl TextLayer {
    pub(super) fn new(face: &'static FontRef<'static>) -> Self {
        Self {
            face,
            items: Vec::new(),
        }
    }

    /// Advance width of `text` in pixels at `size` (ab_glyph pixel scale = line height).
    pub(super) fn width(&self, text: &str, size: f64) -> f64 {
        let font = self.face.as_scaled(PxScale::from(size as f32));
        let mut caret = 0.0f32;
        let mut prev: Option<GlyphId> = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            caret += font.h_advance(id);
            prev = Some(id);
        }
        f64::from(caret)
    }

    /// Height of a line of text at `size` (ascent − descent).
    pub(super) fn height(&self, size: f64) -> f64 {
        let font = self.face.as_scaled(PxScale::from(size as f32));
        f64::from(font.ascent() - font.descent())
    }

    pub(super) fn push(
        &mut self,
        text: &str,
        size: f64,
        color: RGBColor,
        pos: (i32, i32),
        anchor: (HPos, VPos),
    ) {
        self.push_rotated(text, size, color, pos, anchor, Rotation::None);
    }

    pub(super) fn push_rotated(
        &mut self,
        text: &str,
        size: f64,
        color: RGBColor,
        pos: (i32, i32),
        anchor: (HPos, VPos),
        rotation: Rotation,
    ) {
        if text.is_empty() {
            return;
        }
        self.items.push(TextItem {
            text: text.to_string(),
            size,
            color,
            pos,
            anchor,
            rotation,
        });
    }

    /// Greedy word wrap of `text` into lines no wider than `max_w` pixels (a single over-long
    /// word stays on its own line).
    pub(super) fn wrap(&self, text: &str, size: f64, max_w: f64) -> Vec<String> {
        let mut lines: Vec<String> = Vec::new();
        let mut current = String::new();
        for word in text.split_whitespace() {
            if current.is_empty() {
                current = word.to_string();
                continue;
            }
            let candidate = format!("{current} {word}");
            if self.width(&candidate, size) <= max_w {
                current = candidate;
            } else {
                lines.push(std::mem::take(&mut current));
                current = word.to_string();
            }
        }
        if !current.is_empty() {
            lines.push(current);
        }
        lines
    }

    /// Blends every queued item into `rgb` (row-major RGB8, `w` × `h`).
    pub(super) fn blit(&self, rgb: &mut [u8], (w, h): (u32, u32)) {
        for item in &self.items {
            self.blit_item(item, rgb, (w, h));
        }
    }

    fn blit_item(&self, item: &TextItem, rgb: &mut [u8], (w, h): (u32, u32)) {
        let scale = PxScale::from(item.size as f32);
        let font = self.face.as_scaled(scale);
        let ascent = font.ascent();
        let text_w = self.width(&item.text, item.size).ceil() as i32;
        let text_h = self.height(item.size).ceil() as i32;
        let (box_w, box_h) = match item.rotation {
            Rotation::None => (text_w, text_h),
            Rotation::Ccw90 => (text_h, text_w),
        };
        let left = item.pos.0
            - match item.anchor.0 {
                HPos::Left => 0,
                HPos::Center => box_w / 2,
                HPos::Right => box_w,
            };
        let top = item.pos.1
            - match item.anchor.1 {
                VPos::Top => 0,
                VPos::Center => box_h / 2,
                VPos::Bottom => box_h,
            };
        let RGBColor(cr, cg, cb) = item.color;
        let color = [f32::from(cr), f32::from(cg), f32::from(cb)];
        let mut put = |x: i32, y: i32, coverage: f32| {
            if x < 0 || y < 0 || x >= w as i32 || y >= h as i32 {
                return;
            }
            let a = coverage.clamp(0.0, 1.0);
            let i = (y as usize * w as usize + x as usize) * 3;
            if let Some(px) = rgb.get_mut(i..i + 3) {
                for (p, c) in px.iter_mut().zip(color) {
                    let v = f32::from(*p) + (c - f32::from(*p)) * a;
                    *p = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        };

        let mut caret = 0.0f32;
        let mut prev: Option<GlyphId> = None;
        for c in item.text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            let glyph = id.with_scale_and_position(scale, point(caret, ascent));
            caret += font.h_advance(id);
            prev = Some(id);
            let Some(outline) = self.face.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outline.px_bounds();
            let (gx, gy) = (bounds.min.x as i32, bounds.min.y as i32);
            outline.draw(|x, y, coverage| {
                // (tx, ty): pixel in the unrotated text box.
                let (tx, ty) = (gx + x as i32, gy + y as i32);
                let (bx, by) = match item.rotation {
                    Rotation::None => (tx, ty),
                    Rotation::Ccw90 => (ty, text_w - 1 - tx),
                };
                put(left + bx, top + by, coverage);
            });
        }
    }
}
