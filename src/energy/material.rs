//! The sheet's material: the only place where moduli are validated and stiffness constants
//! are made from them.
//!
//! The seed's model (Discrete Elastic Plates): per edge of rest length `l`,
//! `k_s = sqrt(3)/2 Y h l^2` (J); per hinge, `k_b = 2/sqrt(3) Y h^3/12` (J). On an
//! equilateral mesh these reproduce the in-plane modulus `Y h` (with Poisson ratio 1/3) and
//! the cylindrical bending rigidity `D = Y h^3 / 12`.
//!
//! The continuum terms (`membrane`, `discrete_shell`) also need the Poisson ratio `nu`
//! (`material.poisson_ratio`, optional: only the terms that use it ask for it, through
//! [`Material::require_poisson_ratio`]): plane-stress Lame constants
//! `lambda = Y nu / (1 - nu^2)`, `mu = Y / (2 (1 + nu))` (Pa) and the plate rigidity
//! `D = Y h^3 / (12 (1 - nu^2))` (N m).

use serde::{Deserialize, Serialize};

/// Material of the sheet (`[material]` in a scene). `youngs_modulus` and `thickness` are
/// required (no silent default stiffness); `poisson_ratio` only by the terms that use it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Young's modulus `Y` (Pa), finite and > 0.
    pub youngs_modulus: f64,
    /// Thickness `h` (m), finite and > 0.
    pub thickness: f64,
    /// Poisson ratio `nu` (dimensionless), `-1 < nu <= 0.5`; default none. The seed's terms
    /// (`stretch`, `bend`) ignore it (their lattice fixes their own ratio); `membrane` and
    /// `discrete_shell` require it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poisson_ratio: Option<f64>,
}

/// Which material value is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaterialField {
    /// `youngs_modulus` (Pa).
    YoungsModulus,
    /// `thickness` (m).
    Thickness,
    /// `poisson_ratio` (dimensionless).
    PoissonRatio,
}

impl MaterialField {
    /// The field's scene key, e.g. `material.youngs_modulus`.
    pub fn key(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "material.youngs_modulus",
            MaterialField::Thickness => "material.thickness",
            MaterialField::PoissonRatio => "material.poisson_ratio",
        }
    }
    /// The field's SI unit (empty for the dimensionless Poisson ratio).
    pub fn unit(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "Pa",
            MaterialField::Thickness => "m",
            MaterialField::PoissonRatio => "",
        }
    }
    fn label(self) -> &'static str {
        match self {
            MaterialField::YoungsModulus => "youngs_modulus (Pa)",
            MaterialField::Thickness => "thickness (m)",
            MaterialField::PoissonRatio => "poisson_ratio",
        }
    }
    /// What a valid value is, e.g. `a finite value > 0`.
    pub fn expected(self) -> &'static str {
        match self {
            MaterialField::PoissonRatio => "a finite value with -1 < nu <= 0.5",
            _ => "a finite value > 0",
        }
    }
}

/// A material value out of range.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("{} = {value} is invalid: expected {}", .field.label(), .field.expected())]
pub struct MaterialError {
    /// Which value.
    pub field: MaterialField,
    /// The value given.
    pub value: f64,
}

impl Material {
    /// Young's modulus `youngs_modulus` (Pa) and thickness `thickness` (m), no Poisson ratio.
    pub const fn new(youngs_modulus: f64, thickness: f64) -> Self {
        Self { youngs_modulus, thickness, poisson_ratio: None }
    }

    /// The same material with Poisson ratio `nu`.
    pub const fn with_poisson_ratio(self, nu: f64) -> Self {
        Self { poisson_ratio: Some(nu), ..self }
    }

    /// Check that `Y` and `h` are finite and positive and `nu`, if given, in (-1, 0.5] (plane stress: every constant is finite at 0.5, the incompressible sheet
    /// of DisMech's shell examples).
    pub fn validate(&self) -> Result<(), MaterialError> {
        for (field, value) in
            [(MaterialField::YoungsModulus, self.youngs_modulus), (MaterialField::Thickness, self.thickness)]
        {
            if !(value.is_finite() && value > 0.0) {
                return Err(MaterialError { field, value });
            }
        }
        if let Some(nu) = self.poisson_ratio
            && !(nu > -1.0 && nu <= 0.5)
        {
            return Err(MaterialError { field: MaterialField::PoissonRatio, value: nu });
        }
        Ok(())
    }

    /// The Poisson ratio, or an error naming the term kind `kind` that needs it.
    pub fn require_poisson_ratio(&self, kind: &str) -> Result<f64, crate::energy::EnergyError> {
        self.poisson_ratio.ok_or_else(|| crate::energy::EnergyError::NeedsPoissonRatio { kind: kind.to_string() })
    }

    /// Plane-stress Lame constants `(lambda, mu) = (Y nu / (1 - nu^2), Y / (2 (1 + nu)))` (Pa)
    /// for Poisson ratio `nu`.
    pub fn plane_stress_lame(&self, nu: f64) -> (f64, f64) {
        let y = self.youngs_modulus;
        (y * nu / (1.0 - nu * nu), y / (2.0 * (1.0 + nu)))
    }

    /// Plate bending rigidity `D = Y h^3 / (12 (1 - nu^2))` (N m) for Poisson ratio `nu`.
    pub fn plate_rigidity(&self, nu: f64) -> f64 {
        self.bending_rigidity() / (1.0 - nu * nu)
    }

    /// The discrete-shell constant `k_d = D / 6` (J), `D` the [`Material::plate_rigidity`]:
    /// cylindrical bending of a fine equilateral mesh then has energy `1/2 D kappa^2 A`
    /// (derivation in [`crate::energy::discrete_shell`]).
    pub fn discrete_shell_constant(&self, nu: f64) -> f64 {
        self.plate_rigidity(nu) / 6.0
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
        let m = Material::new(1e7, 1e-3);
        // k_b = 2/sqrt(3) * 1e7 * 1e-9 / 12 = 9.6225045e-4 J.
        assert!((m.hinge_stiffness() - 9.622_504_486_493_763e-4).abs() < 1e-16);
        // k_s = sqrt(3)/2 * 1e7 * 1e-3 * 1e-4 = 0.8660254 J for l = 1 cm.
        assert!((m.edge_stiffness(0.01) - 0.866_025_403_784_438_6).abs() < 1e-12);
        // D = 1e7 * 1e-9 / 12 N m.
        assert!((m.bending_rigidity() - 1e-2 / 12.0).abs() < 1e-17);
    }

    #[test]
    fn invalid_values_name_the_field() {
        let e = Material::new(-1.0, 1e-3).validate().unwrap_err();
        assert_eq!(e.field, MaterialField::YoungsModulus);
        assert_eq!(e.to_string(), "youngs_modulus (Pa) = -1 is invalid: expected a finite value > 0");
        let e = Material::new(1.0, f64::NAN).validate().unwrap_err();
        assert_eq!(e.field.key(), "material.thickness");
        for nu in [-1.0, 0.500001, f64::NAN] {
            let e = Material::new(1.0, 1.0).with_poisson_ratio(nu).validate().unwrap_err();
            assert_eq!((e.field.key(), e.field.unit()), ("material.poisson_ratio", ""));
        }
        let e = Material::new(1.0, 1.0).with_poisson_ratio(0.6).validate().unwrap_err();
        assert_eq!(e.to_string(), "poisson_ratio = 0.6 is invalid: expected a finite value with -1 < nu <= 0.5");
        assert!(Material::new(1.0, 1.0).with_poisson_ratio(-0.99).validate().is_ok());
        assert!(Material::new(1.0, 1.0).with_poisson_ratio(0.5).validate().is_ok(), "plane stress at nu = 0.5");
    }

    #[test]
    fn continuum_constants_from_nu() {
        // Y = 1e7 Pa, nu = 0.3: lambda = 3e6 / 0.91 Pa, mu = 1e7 / 2.6 Pa; D = 1e7 * 1e-9 / (12 * 0.91) N m.
        let m = Material::new(1e7, 1e-3).with_poisson_ratio(0.3);
        let (l, mu) = m.plane_stress_lame(0.3);
        assert!((l - 3e6 / 0.91).abs() < 1e-8 && (mu - 1e7 / 2.6).abs() < 1e-8);
        assert!((m.plate_rigidity(0.3) - 1e-2 / (12.0 * 0.91)).abs() < 1e-17);
        assert!((m.discrete_shell_constant(0.3) - 1e-2 / (72.0 * 0.91)).abs() < 1e-18);
        let e = Material::new(1e7, 1e-3).require_poisson_ratio("membrane").unwrap_err();
        assert_eq!(e.to_string(), "term kind \"membrane\" needs material.poisson_ratio (-1 < nu <= 0.5)");
    }
}
