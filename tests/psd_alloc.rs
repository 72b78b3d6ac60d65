//! The PSD projection of a stencil Hessian allocates nothing: nalgebra's symmetric eigen
//! decomposition on static sizes lives on the stack. Checked with a counting global
//! allocator (this test binary only) around the hinge (12 x 12, relative block 9 x 9) and
//! edge (6 x 6, block 3 x 3) kernels in mode `projected`, and the full 12 x 12 projection.

use lamina::diff::{Backend, HessianMode, evaluate, psd};
use lamina::energy::Material;
use lamina::energy::hinge::{Hinge, HingeRest};
use lamina::energy::stretch::{Stretch, StretchRest};
use nalgebra::SVector;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn projection_allocates_nothing() {
    let mat = Material::new(1e7, 1e-3);
    let x =
        SVector::<f64, 12>::from_column_slice(&[0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.005, 0.01, 0.0, 0.005, -0.01, 0.008]);
    let hinge_rest = HingeRest::for_material(-2.0, &mat);
    let xe = SVector::<f64, 6>::from_column_slice(&[0.0, 0.0, 0.0, 0.006, 0.001, 0.0]);
    let edge_rest = StretchRest::for_material(0.01, &mat);
    let full = evaluate(&Hinge, &x, &hinge_rest, Backend::Analytic, HessianMode::Exact).hess;
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut changed = 0;
    for backend in [Backend::Ad, Backend::Analytic] {
        let d = evaluate(&Hinge, &x, &hinge_rest, backend, HessianMode::Projected);
        let e = evaluate(&Stretch, &xe, &edge_rest, backend, HessianMode::Projected);
        let mut h = full;
        changed += usize::from(psd::project::<12, 12>(&mut h));
        std::hint::black_box((d, e, h));
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(changed, 2, "the folded hinge's Hessian is indefinite");
    assert_eq!(after - before, 0, "heap allocations in the projection");
}
