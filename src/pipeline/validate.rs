//! The rules of [`PipelineOptions`], in one place: [`super::run`] starts with them, the C ABI
//! names the fields `options->field` and the CLI names its flags.

use super::PipelineOptions;
use super::stages::{pipeline_field, simplify_options};
use crate::options::{OptionError, positive};

impl PipelineOptions {
    /// `faces` at least 4 (a closed control mesh), `map_size` 0 (automatic) or in 16..=16384,
    /// `map_step` in [0, 1e-3] of the diagonal or -1 (automatic), `level` at most
    /// `displacement::MAX_LEVEL`, `metro_samples` in 1000..=`metro::MAX_SAMPLES`, the
    /// simplifier's own rules
    /// (`fold_samples`, `fold_guard`: [`crate::simplify::SimplifyOptions::check`]),
    /// `chain_joints` in 2..=64, `cycle_seconds` finite and > 0, `cycle_degrees` in [0, 90],
    /// `picture_size` in 64..=4096, `up` finite and non-zero, `animation_pictures` at most 16.
    pub fn validate(&self) -> Result<(), OptionError> {
        let o = self;
        if o.faces < 4 {
            return Err(OptionError::value("faces", o.faces, ": must be at least 4 (a closed control mesh)"));
        }
        if o.map_size != 0 && !(16..=16384).contains(&o.map_size) {
            return Err(OptionError::value(
                "map_size",
                o.map_size,
                ": must be 0 (automatic) or in 16..=16384",
            ));
        }
        if !(o.map_step == super::MAP_STEP_AUTO
            || o.map_step.is_finite() && (0.0..=1e-3).contains(&o.map_step))
        {
            return Err(OptionError::value(
                "map_step",
                o.map_step,
                ": must be in [0, 1e-3] of the diagonal, or -1 (automatic)",
            ));
        }
        let most = crate::displacement::MAX_LEVEL;
        if o.level > most {
            return Err(OptionError::value("level", o.level, format!(": must be at most {most}")));
        }
        let most = crate::metro::MAX_SAMPLES;
        if !(1000..=most).contains(&o.metro_samples) {
            return Err(OptionError::value(
                "metro_samples",
                o.metro_samples,
                format!(": must be in 1000..={most}"),
            ));
        }
        simplify_options(o).check().map_err(pipeline_field)?;
        if !(2..=64).contains(&o.chain_joints) {
            return Err(OptionError::value(
                "chain_joints",
                o.chain_joints,
                ": must be in 2..=64 (the automatic skeleton's joints)",
            ));
        }
        positive("cycle_seconds", Some(o.cycle_seconds))?;
        if !(o.cycle_degrees.is_finite() && (0.0..=90.0).contains(&o.cycle_degrees)) {
            return Err(OptionError::value("cycle_degrees", o.cycle_degrees, ": must be in [0, 90] degrees"));
        }
        if !(64..=4096).contains(&o.picture_size) {
            return Err(OptionError::value("picture_size", o.picture_size, ": must be in 64..=4096 pixels"));
        }
        if !(o.up.iter().all(|c| c.is_finite()) && glam::DVec3::from(o.up).length() > 1e-9) {
            let [x, y, z] = o.up;
            return Err(OptionError::value(
                "up",
                format!("({x}, {y}, {z})"),
                ": must be a finite non-zero vector",
            ));
        }
        if o.animation_pictures > 16 {
            return Err(OptionError::value("animation_pictures", o.animation_pictures, ": at most 16"));
        }
        Ok(())
    }
}
