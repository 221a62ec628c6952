//! A printable model summary: one row per layer with its output shape and parameter count.

use std::fmt;

use burn::module::Module;

use gbac_glimpse::Retina;

use crate::cnn::{Cnn, CnnConfig};
use crate::heads::ActorCritic;

/// One row of a [`ModelSummary`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SummaryRow {
    /// Layer name, e.g. `glimpse.conv1`.
    pub layer: String,
    /// Output shape per sample, e.g. `[32, 12, 12]`.
    pub output: Vec<usize>,
    /// Trainable parameters.
    pub params: usize,
}

/// A model's layer table; `Display` prints it with the total.
///
/// ```
/// use gbac_networks::summary::ModelSummary;
///
/// let mut s = ModelSummary::new("tiny");
/// s.push_params("fc", vec![4], 20);
/// assert_eq!(s.total(), 20);
/// assert!(s.to_string().contains("total"));
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelSummary {
    /// The model's name and configuration, one line.
    pub model: String,
    /// Its layers, in data-flow order.
    pub rows: Vec<SummaryRow>,
}

impl ModelSummary {
    /// An empty table.
    pub fn new(model: impl Into<String>) -> Self {
        Self {
            model: model.into(),
            rows: Vec::new(),
        }
    }

    /// Add a row with an explicit parameter count.
    pub fn push_params(&mut self, layer: impl Into<String>, output: Vec<usize>, params: usize) {
        self.rows.push(SummaryRow {
            layer: layer.into(),
            output,
            params,
        });
    }

    /// Add a row for `module`, counting its parameters.
    pub fn push<M: Module>(&mut self, layer: impl Into<String>, output: Vec<usize>, module: &M) {
        self.push_params(layer, output, module.num_params());
    }

    /// The retina's row: its glimpse shape `[P * C, g, g]`, no parameters.
    pub fn push_retina(&mut self, retina: &Retina) {
        let [c, g, _] = retina.glimpse_shape();
        self.push_params("retina", vec![c, g, g], 0);
    }

    /// Rows for a CNN: `<prefix>.conv1`, ... with their output shapes, then `<prefix>.fc`.
    pub fn push_cnn(&mut self, prefix: &str, cnn: &Cnn, config: &CnnConfig) {
        let shapes = config.layer_shapes();
        for (i, conv) in cnn.convs.iter().enumerate() {
            self.push(format!("{prefix}.conv{}", i + 1), shapes[i].clone(), conv);
        }
        self.push(
            format!("{prefix}.fc"),
            shapes[shapes.len() - 1].clone(),
            &cnn.fc,
        );
    }

    /// Rows for an actor-critic: `actor`, `log_std` (Gaussian actors), `critic`, each
    /// under `prefix.` when `prefix` is not empty.
    pub fn push_heads(&mut self, prefix: &str, heads: &ActorCritic) {
        let name = |leaf: &str| {
            if prefix.is_empty() {
                leaf.to_string()
            } else {
                format!("{prefix}.{leaf}")
            }
        };
        let a = heads.spec().head_outputs();
        self.push(name("actor"), vec![a], &heads.actor);
        if let Some(log_std) = &heads.log_std {
            self.push(name("log_std"), vec![a], log_std);
        }
        self.push(name("critic"), vec![1], &heads.critic);
    }

    /// Sum of the rows' parameters.
    pub fn total(&self) -> usize {
        self.rows.iter().map(|r| r.params).sum()
    }
}

/// `1234567` as `1,234,567`.
pub fn thousands(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, ch) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

impl fmt::Display for ModelSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let shape = |s: &[usize]| {
            format!(
                "[{}]",
                s.iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        let lw = self
            .rows
            .iter()
            .map(|r| r.layer.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let sw = self
            .rows
            .iter()
            .map(|r| shape(&r.output).len())
            .max()
            .unwrap_or(6)
            .max(6);
        let total = thousands(self.total());
        let pw = total.len().max(10);
        writeln!(f, "{}", self.model)?;
        writeln!(
            f,
            "{:<lw$}  {:<sw$}  {:>pw$}",
            "layer", "output", "parameters"
        )?;
        writeln!(f, "{}", "-".repeat(lw + sw + pw + 4))?;
        for r in &self.rows {
            writeln!(
                f,
                "{:<lw$}  {:<sw$}  {:>pw$}",
                r.layer,
                shape(&r.output),
                thousands(r.params)
            )?;
        }
        writeln!(f, "{}", "-".repeat(lw + sw + pw + 4))?;
        write!(f, "{:<lw$}  {:<sw$}  {:>pw$}", "total", "", total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(1_729_449), "1,729,449");
    }
}
