//! Motion clips: a pose per frame at a fixed frame time, for one skeleton.

use super::skeleton::{Pose, Skeleton};
use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    pub name: String,
    /// Seconds between frames (> 0).
    pub frame_time: f64,
    /// Local poses of the clip's skeleton, one per frame.
    pub frames: Vec<Pose>,
}

impl Clip {
    /// Checks every frame against `skeleton` and the frame time.
    pub fn check(&self, skeleton: &Skeleton) -> Result<()> {
        if !(self.frame_time.is_finite() && self.frame_time > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the clip's frame time {} is not a positive number of seconds",
                self.frame_time
            )));
        }
        for (f, pose) in self.frames.iter().enumerate() {
            skeleton.check_pose(pose).map_err(|e| Error::InvalidArgument(format!("frame {f}: {e}")))?;
        }
        Ok(())
    }

    pub fn duration(&self) -> f64 {
        self.frame_time * self.frames.len().saturating_sub(1) as f64
    }

    /// Frames `start..end` (clamped) keeping every `step`-th.
    pub fn subclip(&self, start: usize, end: usize, step: usize) -> Clip {
        let step = step.max(1);
        let end = end.min(self.frames.len());
        let frames =
            self.frames.get(start.min(end)..end).unwrap_or(&[]).iter().step_by(step).cloned().collect();
        Clip { name: self.name.clone(), frame_time: self.frame_time * step as f64, frames }
    }
}
