//! `AEROBAT_PREFIX` sets the default prefix (its own test binary: it changes the
//! process environment).

use aerobat_bus::{prefix_from_env_or, unique_prefix, Bus, BusConfig, DEFAULT_PREFIX, PREFIX_ENV};
use aerobat_messages::{Header, Imu};

#[test]
fn the_environment_sets_the_prefix() {
    let p = unique_prefix("env");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&p);
    std::env::set_var(PREFIX_ENV, &p);
    assert_eq!(BusConfig::new("a").prefix, p);
    assert_eq!(
        prefix_from_env_or("from_config_"),
        p,
        "the environment wins over a config file"
    );
    let a = Bus::new(BusConfig::new("a")).unwrap();
    assert_eq!(a.prefix(), p);
    // A bus given the same prefix explicitly is on the same stack.
    let b = Bus::new(BusConfig::new("b").with_prefix(p.clone())).unwrap();
    let publisher = a.publisher::<Imu>().unwrap();
    let sub = b.subscriber::<Imu>().unwrap();
    publisher
        .publish(&Imu {
            header: Header::new(5, 0),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(sub.receive().unwrap().map(|m| m.header.stamp_ns), Some(5));
    std::env::set_var(PREFIX_ENV, "");
    assert_eq!(BusConfig::new("c").prefix, DEFAULT_PREFIX, "empty means unset");
    std::env::remove_var(PREFIX_ENV);
    assert_eq!(prefix_from_env_or("from_config_"), "from_config_");
}
