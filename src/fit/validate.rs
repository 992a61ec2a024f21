//! The rules of [`FitOptions`], in one place: the C ABI and the CLI call
//! [`FitOptions::validate`] and only name the fields their way.

use super::FitOptions;
use crate::options::{OptionError, non_negative, positive};

impl FitOptions {
    /// The weights and the tolerance finite and >= 0, the sigmas (when given), the refinement's
    /// stiffness and the support finite and > 0, the annealing rate in (0, 1), the normal
    /// agreement in [-1, 1], the gradient step in (0, 1], at least one gradient step and one
    /// final iteration, the Metro samples at most `metro::MAX_SAMPLES` per direction (named
    /// `metro_face_samples`, `metro_edge_samples`), and every excluded, fixed and landmark
    /// vertex below `template_vertices`, every landmark target finite.
    pub fn validate(&self, template_vertices: usize) -> Result<(), OptionError> {
        non_negative("shape_weight", Some(self.shape_weight))?;
        non_negative("data_weight", Some(self.data_weight))?;
        non_negative("landmark_weight", Some(self.landmark_weight))?;
        non_negative("tolerance", Some(self.tolerance))?;
        positive("initial_sigma", self.initial_sigma)?;
        positive("final_sigma", self.final_sigma)?;
        if !(self.anneal_rate > 0.0 && self.anneal_rate < 1.0) {
            return Err(OptionError::value("anneal_rate", self.anneal_rate, ": must be in (0, 1)"));
        }
        positive("refine_stiffness", Some(self.refine_stiffness))?;
        positive("support", Some(self.support))?;
        let agreement = self.normal_agreement;
        if !(agreement.is_finite() && (-1.0..=1.0).contains(&agreement)) {
            return Err(OptionError::value("normal_agreement", agreement, ": must be in [-1, 1]"));
        }
        let step = self.gradient_step;
        if !(step.is_finite() && step > 0.0 && step <= 1.0) {
            return Err(OptionError::value("gradient_step", step, ": must be in (0, 1]"));
        }
        if let Some(m) = &self.metro {
            m.validate().map_err(|mut e| {
                e.field = if e.field == "face_samples" { "metro_face_samples" } else { "metro_edge_samples" };
                e
            })?;
        }
        for (field, count) in
            [("gradient_steps", self.gradient_steps), ("final_iterations", self.final_iterations)]
        {
            if count == 0 {
                return Err(OptionError::value(field, 0, ": must be at least 1"));
            }
        }
        let n = template_vertices;
        let out_of_range = format!(", out of range: the template has {n} vertices");
        for (field, list) in [("excluded", &self.excluded), ("fixed", &self.fixed)] {
            if let Some(i) = list.iter().position(|&v| v as usize >= n) {
                return Err(OptionError::element(field, i, list[i], out_of_range));
            }
        }
        for (k, l) in self.landmarks.iter().enumerate() {
            if l.vertex as usize >= n {
                return Err(OptionError::element(
                    "landmarks",
                    k,
                    format!("vertex {}", l.vertex),
                    out_of_range,
                ));
            }
            if !l.target.is_finite() {
                let t = l.target;
                return Err(OptionError::element(
                    "landmarks",
                    k,
                    format!("({}, {}, {})", t.x, t.y, t.z),
                    ": the target is not finite",
                ));
            }
        }
        Ok(())
    }
}
