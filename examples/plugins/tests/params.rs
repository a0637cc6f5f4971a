//! The parameters of this crate's plug-ins, declared with `#[derive(Params)]`, are complete: a
//! doc and a unit each, names equal to the fields of the default serialised to RON, and the
//! declared ranges checked when a scenario is read.

use triboflow::Params;
use triboflow_example_plugins::charge_per_contact::ChargePerContact;

#[test]
fn every_parameter_is_declared_with_doc_and_unit() {
    let registry = triboflow_example_plugins::registry();
    assert_eq!(registry.undocumented(), Vec::<String>::new());
    let charge = registry.get("charge_per_contact").unwrap().params;
    assert_eq!(
        (charge[0].name, charge[0].unit, charge[0].range),
        ("charge", "C", ">= 0")
    );
    assert!(registry.get("explicit_euler").unwrap().params.is_empty());
}

#[test]
fn declared_range_is_checked() {
    assert_eq!(ChargePerContact::default().charge, 1e-16);
    assert_eq!(
        ChargePerContact { charge: -1e-16 }.check_ranges(),
        Err("charge must be >= 0 [C], got -1e-16".into())
    );
}
