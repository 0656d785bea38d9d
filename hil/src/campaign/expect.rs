//! Expectations on a case's JSON file: `PATH OP VALUE`, e.g. `detumble_all_s < 5400`,
//! `status == "complete"`, `answer_latency_us.p99_us < 20000` (a dotted path into nested
//! objects; `<`, `<=`, `>`, `>=` compare numbers, `==` and `!=` any value).

use super::fields::Fields;
use serde_json::Value;

/// A comparison operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// `==`
    Eq,
    /// `!=`
    Ne,
}

impl Op {
    const ALL: [(&'static str, Op); 6] = [
        ("<=", Op::Le),
        (">=", Op::Ge),
        ("==", Op::Eq),
        ("!=", Op::Ne),
        ("<", Op::Lt),
        (">", Op::Gt),
    ];

    fn orders(self) -> bool {
        matches!(self, Op::Lt | Op::Le | Op::Gt | Op::Ge)
    }
}

/// One parsed expectation.
#[derive(Debug, Clone, PartialEq)]
pub struct Expectation {
    /// As written in the campaign file.
    pub text: String,
    /// The dotted path.
    pub path: String,
    /// The operator.
    pub op: Op,
    /// The value compared with (a number, string, bool or null).
    pub value: Value,
}

/// What one expectation found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The check, for people (`detumble_all_s < 5400`).
    pub check: String,
    /// The value measured, as JSON text (`null`, `3581.2`, `"complete"`), or what was missing.
    pub measured: String,
    /// Whether it held.
    pub pass: bool,
}

impl Expectation {
    /// Parses `text`, its path checked against `fields`.
    pub fn parse(text: &str, fields: &Fields) -> Result<Self, String> {
        let (at, sym, op) = Op::ALL
            .iter()
            .filter_map(|(s, op)| text.find(s).map(|i| (i, *s, *op)))
            .min_by_key(|(i, s, _)| (*i, usize::MAX - s.len()))
            .ok_or("no operator (one of < <= > >= == !=): write it as `FIELD OP VALUE`")?;
        let path = text[..at].trim();
        let raw = text[at + sym.len()..].trim();
        if path.is_empty() || !path.split('.').all(is_key) {
            return Err(format!(
                "`{path}` is not a field name (letters, digits, _ and dots between)"
            ));
        }
        fields.check(path)?;
        let value: Value = serde_json::from_str(raw).map_err(|_| {
            format!(
                "`{raw}` is not a value: a number, a string in double quotes, true, false or null"
            )
        })?;
        if value.is_array() || value.is_object() {
            return Err(format!(
                "`{raw}`: compare with a number, string, bool or null"
            ));
        }
        if op.orders() && !value.is_number() {
            return Err(format!("`{sym}` compares numbers; `{raw}` is not one"));
        }
        Ok(Self {
            text: text.trim().to_string(),
            path: path.to_string(),
            op,
            value,
        })
    }

    /// Checks the expectation against the case's JSON document.
    pub fn check(&self, doc: &Value) -> Verdict {
        let found = self.path.split('.').try_fold(doc, |v, k| v.get(k));
        let (measured, pass) = match found {
            None => (format!("absent (no `{}` in the file)", self.path), false),
            Some(v) => (v.to_string(), self.holds(v)),
        };
        Verdict {
            check: self.text.clone(),
            measured,
            pass,
        }
    }

    fn holds(&self, v: &Value) -> bool {
        match self.op {
            Op::Eq => same(v, &self.value),
            Op::Ne => !same(v, &self.value),
            op => match (v.as_f64(), self.value.as_f64()) {
                (Some(a), Some(b)) => match op {
                    Op::Lt => a < b,
                    Op::Le => a <= b,
                    Op::Gt => a > b,
                    _ => a >= b,
                },
                // null (never reached), a string: an ordering cannot hold.
                _ => false,
            },
        }
    }
}

/// Equality with numbers compared as numbers (`0 == 0.0`).
fn same(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

fn is_key(k: &str) -> bool {
    !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

#[cfg(test)]
mod tests {
    use super::super::fields::known;
    use super::super::spec::Kind;
    use super::*;

    fn e(s: &str) -> Result<Expectation, String> {
        Expectation::parse(s, &known(Kind::Run, false))
    }

    #[test]
    fn parses_paths_operators_and_values() {
        let x = e("answer_latency_us.p99_us <= 20000").unwrap();
        assert_eq!(
            (x.path.as_str(), x.op),
            ("answer_latency_us.p99_us", Op::Le)
        );
        assert_eq!(
            e("status == \"complete\"").unwrap().value,
            Value::from("complete")
        );
        assert_eq!(e("detumble_x_s != null").unwrap().op, Op::Ne);
    }

    #[test]
    fn malformed_expressions_are_refused() {
        assert!(e("frames_rejected 0").unwrap_err().contains("no operator"));
        assert!(e("frames_rejected == zero")
            .unwrap_err()
            .contains("not a value"));
        assert!(e("status < \"a\"")
            .unwrap_err()
            .contains("compares numbers"));
        assert!(e("== 1").unwrap_err().contains("not a field"));
        assert!(e("frames_rejekted == 0")
            .unwrap_err()
            .contains("unknown field"));
    }

    #[test]
    fn checks_say_what_was_measured() {
        let doc = serde_json::json!({"detumble_all_s": 3600.5, "status": "complete",
            "detumble_x_s": null, "answer_latency_us": {"p99_us": 25000}});
        let v = e("detumble_all_s < 5400").unwrap().check(&doc);
        assert!(v.pass && v.measured == "3600.5");
        let v = e("answer_latency_us.p99_us < 20000").unwrap().check(&doc);
        assert!(!v.pass && v.measured == "25000");
        assert!(!e("detumble_x_s < 10").unwrap().check(&doc).pass);
        assert!(e("detumble_x_s == null").unwrap().check(&doc).pass);
        assert!(e("status == \"complete\"").unwrap().check(&doc).pass);
        assert!(!e("frames_rejected == 0").unwrap().check(&doc).pass);
    }
}
