use super::is_host_port;

#[test]
fn addresses_are_ip_or_host_name_with_a_port() {
    for ok in [
        "127.0.0.1:7700",
        "[::1]:7700",
        "localhost:7700",
        "leader-host.lab:7700",
    ] {
        assert!(is_host_port(ok), "{ok}");
    }
    for bad in [
        "localhost",
        "localhost:",
        ":7700",
        "host:0",
        "host:99999",
        "::1:7700",
        "a b:1",
    ] {
        assert!(!is_host_port(bad), "{bad}");
    }
}
