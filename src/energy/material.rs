//! The sheet's material: the only place where moduli are validated and stiffness constants
//! are made from them.
//!
//! The seed's model (Discrete Elastic Plates): per edge of rest length `l`,
//! `k_s = sqrt(3)/2 Y h l^2` (J); per hinge, `k_b = 2/sqrt(3) Y h^3/12` (J). On an
//! equilateral mesh these reproduce the in-plane modulus `Y h` (with Poisson ratio 1/3) and
//! the cylindrical bending rigidity `D = Y h^3 / 12`.

use serde::{Deserialize, Serialize};

/// Material of the sheet (`[material]` in a scene). Both fields are required (no silent
/// default stiffness).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Young's modulus `Y` (Pa), finite and > 0.
    pub youngs_modulus: f64,
    /// Thickness `h` (m), finite and > 0.
    pub thickness: f64,
}

/// Which material value is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaterialField {
    /// `youngs_modulus` (Pa).
    YoungsModulus,
    /// `thickness` (m).
    Thickness,
}

impl MaterialField {
    /// The field's scene key, e.g. `material.youngs_modulus`.
    pub fn key(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "material.youngs_modulus",
            MaterialField::Thickness => "material.thickness",
        }
    }
    /// The field's SI unit.
    pub fn unit(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "Pa",
            MaterialField::Thickness => "m",
        }
    }
    fn label(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "youngs_modulus (Pa)",
            MaterialField::Thickness => "thickness (m)",
        }
    }
}

/// A material value out of range.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("{} = {value} is invalid: expected a finite value > 0", .field.label())]
pub struct MaterialError {
    /// Which value.
    pub field: MaterialField,
    /// The value given.
    pub value: f64,
}

impl Material {
    /// Check that `Y` and `h` are finite and positive.
    pub fn validate(&self) -> Result<(), MaterialError> {
        for (field, value) in
            [(MaterialField::YoungsModulus, self.youngs_modulus), (MaterialField::Thickness, self.thickness)]
        {
            if !(value.is_finite() && value > 0.0) {
                return Err(MaterialError { field, value });
            }
        }
        Ok(())
    }

    /// Cylindrical bending rigidity `D = Y h^3 / 12` (N m) of a continuum plate; the hinge
    /// model on an equilateral mesh reproduces it for cylindrical bending.
    pub fn bending_rigidity(&self) -> f64 {
        self.youngs_modulus * self.thickness.powi(3) / 12.0
    }

    /// The hinge stiffness `k_b = 2/sqrt(3) Y h^3 / 12` (J).
    pub fn hinge_stiffness(&self) -> f64 {
        2.0 / 3f64.sqrt() * self.youngs_modulus * self.thickness.powi(3) / 12.0
    }

    /// The edge spring stiffness `k_s = sqrt(3)/2 Y h l^2` (J) of an edge of rest length
    /// `rest_length` (m).
    pub fn edge_stiffness(&self, rest_length: f64) -> f64 {
        3f64.sqrt() / 2.0 * self.youngs_modulus * self.thickness * rest_length * rest_length
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stiffness_constants_of_the_seed_model() {
        let m = Material { youngs_modulus: 1e7, thickness: 1e-3 };
        // k_b = 2/sqrt(3) * 1e7 * 1e-9 / 12 = 9.6225045e-4 J.
        assert!((m.hinge_stiffness() - 9.622_504_486_493_763e-4).abs() < 1e-16);
        // k_s = sqrt(3)/2 * 1e7 * 1e-3 * 1e-4 = 0.8660254 J for l = 1 cm.
        assert!((m.edge_stiffness(0.01) - 0.866_025_403_784_438_6).abs() < 1e-12);
        // D = 1e7 * 1e-9 / 12 N m.
        assert!((m.bending_rigidity() - 1e-2 / 12.0).abs() < 1e-17);
    }

    #[test]
    fn invalid_values_name_the_field() {
        let e = Material { youngs_modulus: -1.0, thickness: 1e-3 }.validate().unwrap_err();
        assert_eq!(e.field, MaterialField::YoungsModulus);
        assert_eq!(e.to_string(), "youngs_modulus (Pa) = -1 is invalid: expected a finite value > 0");
        let e = Material { youngs_modulus: 1.0, thickness: f64::NAN }.validate().unwrap_err();
        assert_eq!(e.field.key(), "material.thickness");
    }
}
