//! The rules of [`AtlasOptions`] and [`BakeOptions`], in one place: the C ABI and the CLI call
//! their `validate()` and only name the fields their way.

use super::atlas::MAX_ATLAS_SIZE;
use super::{AtlasOptions, BakeOptions};
use crate::options::{OptionError, non_negative, positive};

/// Largest gutter of a bake, in texels.
pub(crate) const MAX_BAKE_GUTTER: f64 = 64.0;

impl AtlasOptions {
    /// `width` and `height` in [1, MAX_ATLAS_SIZE], `gutter_texels` finite, >= 0 and narrow
    /// enough that 2 gutters + 1 texel fit the shorter side (the charts lie a gutter plus half
    /// a texel inside the border; a wider one leaves no room, and 1e20 used to allocate without
    /// bound: issue 20).
    pub fn validate(&self) -> Result<(), OptionError> {
        let &AtlasOptions { width, height, gutter_texels: gutter } = self;
        for (field, v) in [("width", width), ("height", height)] {
            if !(1..=MAX_ATLAS_SIZE).contains(&v) {
                return Err(OptionError::value(field, v, format!(": must be in [1, {MAX_ATLAS_SIZE}]")));
            }
        }
        non_negative("gutter_texels", Some(gutter))?;
        if 2.0 * gutter + 1.0 > width.min(height) as f64 {
            return Err(OptionError::value(
                "gutter_texels",
                gutter,
                format!(
                    ": too wide, the charts do not fit a {width}x{height} atlas (2 gutters + 1 texel must fit its shorter side)"
                ),
            ));
        }
        Ok(())
    }
}

impl BakeOptions {
    /// `gutter_texels` in [0, 64], `max_abs_d` (when given) finite and > 0.
    pub fn validate(&self) -> Result<(), OptionError> {
        let g = self.gutter_texels;
        if !(g.is_finite() && (0.0..=MAX_BAKE_GUTTER).contains(&g)) {
            return Err(OptionError::value(
                "gutter_texels",
                g,
                format!(": must be in [0, {MAX_BAKE_GUTTER}]"),
            ));
        }
        positive("max_abs_d", self.max_abs_d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atlas_and_bake_rules_name_the_field() {
        assert!(AtlasOptions::default().validate().is_ok() && BakeOptions::default().validate().is_ok());
        let atlas = |width, height, gutter_texels| AtlasOptions { width, height, gutter_texels }.validate();
        assert_eq!(atlas(0, 16, 2.0).unwrap_err().to_string(), "width is 0: must be in [1, 32768]");
        assert_eq!(atlas(16, 40000, 2.0).unwrap_err().field, "height");
        assert_eq!(
            atlas(16, 16, -1.0).unwrap_err().to_string(),
            "gutter_texels is -1: must be finite and >= 0"
        );
        // 2 * 7.5 + 1 = 16 fits a 16-texel side; 7.6 does not.
        assert!(atlas(16, 64, 7.5).is_ok());
        assert!(atlas(64, 16, 7.6).unwrap_err().to_string().contains(": too wide"));
        let bake = |gutter_texels, max_abs_d| {
            BakeOptions { gutter_texels, max_abs_d, ..Default::default() }.validate()
        };
        assert_eq!(bake(65.0, None).unwrap_err().to_string(), "gutter_texels is 65: must be in [0, 64]");
        assert!(bake(f64::NAN, None).is_err() && bake(64.0, Some(1.0)).is_ok());
        assert_eq!(bake(2.0, Some(-1.0)).unwrap_err().to_string(), "max_abs_d is -1: must be finite and > 0");
    }
}
