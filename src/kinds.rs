//! The built-in term kinds: the one place lamina's own kinds are registered, above
//! [`crate::energy`] (the registry and the energies) and [`crate::contact`] (the contact
//! kinds, which build on the energy house), so that neither imports the other's
//! registration.

use crate::energy::Registry;

impl Registry {
    /// lamina's own kinds (one line each, the same call a user makes).
    pub fn builtin() -> Self {
        use crate::energy as e;
        let mut r = Self::empty();
        r.add::<e::stretch::Stretch>();
        r.add::<e::hinge::Hinge>();
        r.add::<e::tether::Tether>();
        r.add::<e::membrane::Membrane>();
        r.add::<e::discrete_shell::DiscreteShell>();
        r.add::<e::midedge::MidEdge>();
        r.add::<e::pressure::Pressure>();
        r.add::<e::actuated_bend::ActuatedHinge>();
        r.add::<crate::contact::self_contact::SelfContact>();
        r.add::<crate::contact::obstacle::Obstacle>();
        r.add::<e::viscous_damping::ViscousDamping>();
        r.add::<e::drag::Drag>();
        r.add::<e::buoyancy::Buoyancy>();
        r
    }
}
