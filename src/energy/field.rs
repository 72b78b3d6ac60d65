//! Output fields of a term ([`crate::energy::ElasticTerm::output_fields`]): named arrays on
//! the nodes or the triangles that the frame writers ([`crate::io::vtu`]) add to every
//! frame, so that a term can show what it does (contact forces, gaps) without the writers
//! naming it.
//!
//! Fields of the same name from several terms are merged into one array by the field's
//! [`Merge`] rule (two obstacles' `contact_force` are summed, their `min_gap` is the
//! smaller); fields of one name must agree in location, component count and unit, else the
//! later ones are written under `<term>_<name>`.

/// Where a field's values live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldLocation {
    /// One tuple per node (VTK point data), in node order.
    Point,
    /// One tuple per triangle (VTK cell data), in the mesh's triangle order.
    Cell,
}

/// How the arrays of one name from several terms combine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Merge {
    /// Entry by entry sum (forces).
    Sum,
    /// Entry by entry minimum (gaps).
    Min,
}

/// One output array.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// The array's name in the frame (e.g. `contact_force`).
    pub name: String,
    /// The unit of every value (SI, e.g. "N", "m"), for documentation.
    pub unit: &'static str,
    /// Nodes or triangles.
    pub location: FieldLocation,
    /// Components per tuple (3 for a vector, 1 for a scalar).
    pub components: usize,
    /// How arrays of this name from several terms combine.
    pub merge: Merge,
    /// `components` values per node or triangle, tuple after tuple; finite.
    pub values: Vec<f64>,
}

impl Field {
    /// A nodal force array `name` (N, 3 per node, summed across terms), e.g.
    /// `contact_force`.
    pub fn nodal_force(name: &str, values: Vec<f64>) -> Field {
        Field { name: name.into(), unit: "N", location: FieldLocation::Point, components: 3, merge: Merge::Sum, values }
    }

    /// The contact terms' `min_gap` (m, one per triangle, the smaller across terms).
    pub fn min_gap(values: Vec<f64>) -> Field {
        Field {
            name: "min_gap".into(),
            unit: "m",
            location: FieldLocation::Cell,
            components: 1,
            merge: Merge::Min,
            values,
        }
    }

    /// True if `other` can be merged into `self` (same name, location, components, unit,
    /// rule and length).
    fn compatible(&self, other: &Field) -> bool {
        self.name == other.name
            && self.location == other.location
            && self.components == other.components
            && self.unit == other.unit
            && self.merge == other.merge
            && self.values.len() == other.values.len()
    }
}

/// Merge the fields `(term name, field)` by name (module docs); first appearance order.
pub fn merge_fields(fields: impl IntoIterator<Item = (String, Field)>) -> Vec<Field> {
    let mut out: Vec<Field> = Vec::new();
    for (term, mut f) in fields {
        match out.iter_mut().find(|o| o.name == f.name) {
            Some(o) if o.compatible(&f) => {
                for (a, b) in o.values.iter_mut().zip(&f.values) {
                    *a = match o.merge {
                        Merge::Sum => *a + b,
                        Merge::Min => a.min(*b),
                    };
                }
            }
            Some(_) => {
                f.name = format!("{term}_{}", f.name);
                out.push(f);
            }
            None => out.push(f),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, merge: Merge, values: Vec<f64>) -> Field {
        Field { name: name.into(), unit: "m", location: FieldLocation::Cell, components: 1, merge, values }
    }

    #[test]
    fn fields_of_one_name_merge_by_their_rule() {
        let merged = merge_fields([
            ("a".to_string(), field("min_gap", Merge::Min, vec![1.0, 5.0])),
            ("a".to_string(), field("force", Merge::Sum, vec![1.0, 2.0])),
            ("b".to_string(), field("min_gap", Merge::Min, vec![3.0, 2.0])),
            ("b".to_string(), field("force", Merge::Sum, vec![0.5, 0.5])),
            ("c".to_string(), field("force", Merge::Sum, vec![1.0, 1.0, 1.0])),
        ]);
        assert_eq!(merged.len(), 3);
        assert_eq!(merged[0].values, vec![1.0, 2.0]);
        assert_eq!(merged[1].values, vec![1.5, 2.5]);
        assert_eq!((merged[2].name.as_str(), merged[2].values.len()), ("c_force", 3));
    }
}
