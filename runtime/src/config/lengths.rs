//! Arrays longer than their key takes. Serde fills a fixed-size array
//! (`beta = [β_base, β_link2, β_ee]`) from the first elements of a TOML
//! array and, under the `toml` crate, says nothing of the rest: a fourth
//! value, of any type, was dropped unseen. So every array of the text is
//! held against the same key of the parsed value written back: a different
//! length is an error naming the key.

use toml::Value;

/// The first key (dotted, with `[i]` for an element of an array of tables)
/// at which the text `given` holds an array of another length than the
/// parsed configuration `parsed` written back: `(key, given, taken)`.
pub fn first_mismatch(given: &toml::Table, parsed: &Value) -> Option<(String, usize, usize)> {
    let Value::Table(parsed) = parsed else {
        return None;
    };
    table(given, parsed, "")
}

fn table(
    given: &toml::Table,
    parsed: &toml::Table,
    prefix: &str,
) -> Option<(String, usize, usize)> {
    given.iter().find_map(|(key, g)| {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        value(g, parsed.get(key)?, &path)
    })
}

fn value(given: &Value, parsed: &Value, path: &str) -> Option<(String, usize, usize)> {
    match (given, parsed) {
        (Value::Table(g), Value::Table(p)) => table(g, p, path),
        (Value::Array(g), Value::Array(p)) if g.len() != p.len() => {
            Some((path.to_string(), g.len(), p.len()))
        }
        (Value::Array(g), Value::Array(p)) => g
            .iter()
            .zip(p)
            .enumerate()
            .find_map(|(i, (g, p))| value(g, p, &format!("{path}[{i}]"))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_longer_array_is_found_by_its_key_and_a_nested_one_too() {
        let parsed: Value = toml::from_str("[a]\nb = [1, 2, 3]\n[[c]]\nd = [1, 2]\n").unwrap();
        let given = |t: &str| -> toml::Table { toml::from_str(t).unwrap() };
        assert_eq!(
            first_mismatch(&given("[a]\nb = [1, 2, 3]\n"), &parsed),
            None
        );
        assert_eq!(
            first_mismatch(&given("[a]\nb = [1, 2, 3, \"x\"]\n"), &parsed),
            Some(("a.b".into(), 4, 3))
        );
        assert_eq!(
            first_mismatch(&given("[[c]]\nd = [1, 2, 3]\n"), &parsed),
            Some(("c[0].d".into(), 3, 2))
        );
        // A scalar where the value is an array (a shorthand), and keys the
        // written-back value does not hold, are the parser's business.
        assert_eq!(
            first_mismatch(&given("[a]\nb = 5\nz = [1]\n"), &parsed),
            None
        );
    }
}
