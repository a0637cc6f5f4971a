//! `#[derive(Params)]`: a system's parameters declared once, on the fields of its parameter
//! struct. Used through its re-export `triboflow_systems::Params` (the generated code names the
//! crate `triboflow_systems`, so a crate that derives `Params` depends on it).
//!
//! ```ignore
//! /// Parameters of `porosity`.
//! #[derive(Clone, Debug, Serialize, Deserialize, Params)]
//! #[serde(default, deny_unknown_fields)]
//! pub struct PorosityParams {
//!     /// Volume or Hoomans (quasi-2D only).
//!     #[param(unit = "-")]
//!     pub mapping: PorosityMapping,
//!     /// Lower bound of the porosity the gas sees.
//!     #[param(unit = "-", default = 0.3, above = 0.0, below = 1.0)]
//!     pub min_porosity: f64,
//! }
//! ```
//!
//! Every field needs a `///` doc comment (its documentation) and `#[param(unit = "...")]` ("-"
//! for a dimensionless one); a field without either is a compile error at the field. The other
//! keys of `#[param(...)]`, all optional:
//!
//! - `default = EXPR`: the field's default (without it: the type's `Default::default()`);
//! - a range, checked by `Params::check_ranges`: `min = EXPR` (value >= EXPR), `above = EXPR`
//!   (value > EXPR), `max = EXPR` (value <= EXPR), `below = EXPR` (value < EXPR), at most one
//!   lower and one upper bound, and `finite` (no bound, but a finite value). A floating-point
//!   value must also be finite when a range is given. On an `Option` field the range applies to
//!   the value inside `Some` (`None` passes). Ranges fit numeric fields; enums, tuples and
//!   vectors get unit, doc and default only.
//!
//! It generates `impl Default` from the defaults and `impl triboflow_systems::params::Params`:
//! `PARAMS` (per field: the serde name, unit, doc, the default's source text as a scenario
//! writes it, `Auto` for `CoulombKernel::Auto`, the range as text
//! such as `> 0` or `[0, 1]`) and `check_ranges`, whose error names the parameter, the range
//! and the value given (e.g. "restitution must be in (0, 1], got 1.5").

use proc_macro::TokenStream;
use proc_macro2::TokenStream as TokenStream2;
use quote::{ToTokens, quote};
use syn::spanned::Spanned;
use syn::{Data, DeriveInput, Expr, Fields, LitStr, Type, parse_macro_input};

#[proc_macro_derive(Params, attributes(param))]
pub fn derive_params(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    expand(&input)
        .unwrap_or_else(syn::Error::into_compile_error)
        .into()
}

/// One bound of a range.
struct Bound {
    expr: Expr,
    inclusive: bool,
}

/// What `#[param(...)]` and the doc comment say about one field.
struct Param {
    ident: syn::Ident,
    name: String,
    doc: String,
    unit: String,
    default: Option<Expr>,
    lower: Option<Bound>,
    upper: Option<Bound>,
    finite: bool,
    optional: bool,
}

fn expand(input: &DeriveInput) -> syn::Result<TokenStream2> {
    let ty = &input.ident;
    let (imp, generics, where_clause) = input.generics.split_for_impl();
    let Data::Struct(data) = &input.data else {
        return Err(syn::Error::new_spanned(
            ty,
            "#[derive(Params)] needs a struct with named fields",
        ));
    };
    let fields = match &data.fields {
        Fields::Named(named) => named
            .named
            .iter()
            .map(parse_field)
            .collect::<syn::Result<Vec<_>>>()?,
        Fields::Unit => Vec::new(),
        Fields::Unnamed(f) => {
            return Err(syn::Error::new_spanned(
                f,
                "#[derive(Params)] needs named fields (each is a scenario parameter)",
            ));
        }
    };
    let default_body = if matches!(data.fields, Fields::Unit) {
        quote!(#ty)
    } else {
        let inits = fields.iter().map(|p| {
            let ident = &p.ident;
            match &p.default {
                Some(e) => quote!(#ident: #e),
                None => quote!(#ident: ::core::default::Default::default()),
            }
        });
        quote!(#ty { #(#inits,)* })
    };
    let docs = fields.iter().map(|p| {
        let (name, unit, doc) = (&p.name, &p.unit, &p.doc);
        let default = p.default.as_ref().map(default_text).unwrap_or_default();
        let range = range_text(p);
        quote! {
            ::triboflow_systems::params::ParamDoc {
                name: #name,
                unit: #unit,
                doc: #doc,
                default: #default,
                range: #range,
            }
        }
    });
    let checks = fields.iter().filter_map(range_check);
    Ok(quote! {
        impl #imp ::core::default::Default for #ty #generics #where_clause {
            fn default() -> Self {
                #default_body
            }
        }

        impl #imp ::triboflow_systems::params::Params for #ty #generics #where_clause {
            const PARAMS: &'static [::triboflow_systems::params::ParamDoc] = &[#(#docs),*];

            fn check_ranges(&self) -> ::core::result::Result<(), ::std::string::String> {
                #(#checks)*
                ::core::result::Result::Ok(())
            }
        }
    })
}

fn parse_field(field: &syn::Field) -> syn::Result<Param> {
    let ident = field.ident.clone().expect("named field");
    let mut p = Param {
        name: serde_name(field).unwrap_or_else(|| ident.to_string()),
        doc: doc_text(field),
        ident,
        unit: String::new(),
        default: None,
        lower: None,
        upper: None,
        finite: false,
        optional: is_option(&field.ty),
    };
    let mut unit = None;
    for attr in field.attrs.iter().filter(|a| a.path().is_ident("param")) {
        attr.parse_nested_meta(|meta| {
            let key = meta
                .path
                .get_ident()
                .map(|i| i.to_string())
                .unwrap_or_default();
            let bound = |inclusive: bool| -> syn::Result<Bound> {
                Ok(Bound {
                    expr: meta.value()?.parse()?,
                    inclusive,
                })
            };
            let twice = |what: &str| meta.error(format!("`{}`: {what}", p.name));
            match key.as_str() {
                "unit" => unit = Some(meta.value()?.parse::<LitStr>()?.value()),
                "default" => p.default = Some(meta.value()?.parse()?),
                "min" | "above" if p.lower.is_some() => {
                    return Err(twice("at most one lower bound (`min` or `above`)"));
                }
                "max" | "below" if p.upper.is_some() => {
                    return Err(twice("at most one upper bound (`max` or `below`)"));
                }
                "min" => p.lower = Some(bound(true)?),
                "above" => p.lower = Some(bound(false)?),
                "max" => p.upper = Some(bound(true)?),
                "below" => p.upper = Some(bound(false)?),
                "finite" => p.finite = true,
                _ => {
                    return Err(meta.error(
                        "unknown key: expected unit, default, min, above, max, below or finite",
                    ));
                }
            }
            Ok(())
        })?;
    }
    let span = field.ident.as_ref().map_or(field.span(), |i| i.span());
    if p.doc.is_empty() {
        return Err(syn::Error::new(
            span,
            format!(
                "parameter `{}` has no doc comment: a `///` comment on the field is its documentation",
                p.name
            ),
        ));
    }
    match unit {
        Some(u) if !u.trim().is_empty() => p.unit = u,
        _ => {
            return Err(syn::Error::new(
                span,
                format!(
                    "parameter `{}` has no unit: add #[param(unit = \"...\")] (\"-\" if dimensionless)",
                    p.name
                ),
            ));
        }
    }
    Ok(p)
}

/// The field's `///` comment as one line (Markdown escapes of brackets removed).
fn doc_text(field: &syn::Field) -> String {
    let mut lines = Vec::new();
    for attr in field.attrs.iter().filter(|a| a.path().is_ident("doc")) {
        if let syn::Meta::NameValue(nv) = &attr.meta
            && let Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) = &nv.value
        {
            let line = s.value();
            let line = line.trim();
            if !line.is_empty() {
                lines.push(line.replace("\\[", "[").replace("\\]", "]"));
            }
        }
    }
    lines.join(" ")
}

/// `#[serde(rename = "...")]` of the field, if any.
fn serde_name(field: &syn::Field) -> Option<String> {
    let mut name = None;
    for attr in field.attrs.iter().filter(|a| a.path().is_ident("serde")) {
        // Other serde keys are serde's to check; only `rename` matters here.
        let _ = attr.parse_nested_meta(|meta| {
            if meta.path.is_ident("rename") {
                name = Some(meta.value()?.parse::<LitStr>()?.value());
            } else if meta.input.peek(syn::Token![=]) {
                meta.value()?.parse::<Expr>()?;
            }
            Ok(())
        });
    }
    name
}

fn is_option(ty: &Type) -> bool {
    matches!(ty, Type::Path(p) if p.qself.is_none()
        && p.path.segments.last().is_some_and(|s| s.ident == "Option"))
}

/// Source text of an expression, with the spacing of the token printer tidied
/// (`Cutoff :: Radii (10.0)` -> `Cutoff::Radii(10.0)`).
fn source_text(e: &Expr) -> String {
    let mut s = e.to_token_stream().to_string();
    for (from, to) in [
        (" :: ", "::"),
        (":: ", "::"),
        (" (", "("),
        ("( ", "("),
        (" )", ")"),
        (" ,", ","),
        (" .", "."),
        ("- ", "-"),
    ] {
        s = s.replace(from, to);
    }
    s
}

/// A default as a scenario writes it: the source text, without the `Type::` before an enum
/// variant (`CoulombKernel::Auto` -> `Auto`, `Cutoff::Radii(1.0)` -> `Radii(1.0)`).
fn default_text(e: &Expr) -> String {
    let s = source_text(e);
    match s.split_once("::") {
        Some((ty, rest))
            if ty.chars().all(|c| c.is_alphanumeric() || c == '_')
                && rest.starts_with(|c: char| c.is_ascii_uppercase()) =>
        {
            rest.to_string()
        }
        _ => s,
    }
}

/// A bound as text: a float literal without its trailing `.0` (`0.0` -> `0`).
fn bound_text(b: &Bound) -> String {
    let s = source_text(&b.expr);
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

/// `> 0`, `>= 1`, `[0, 1]`, `(0, 1]`, `finite` or empty.
fn range_text(p: &Param) -> String {
    match (&p.lower, &p.upper) {
        (Some(lo), Some(hi)) => format!(
            "{}{}, {}{}",
            if lo.inclusive { "[" } else { "(" },
            bound_text(lo),
            bound_text(hi),
            if hi.inclusive { "]" } else { ")" }
        ),
        (Some(lo), None) => format!(
            "{} {}",
            if lo.inclusive { ">=" } else { ">" },
            bound_text(lo)
        ),
        (None, Some(hi)) => format!(
            "{} {}",
            if hi.inclusive { "<=" } else { "<" },
            bound_text(hi)
        ),
        (None, None) if p.finite => "finite".into(),
        (None, None) => String::new(),
    }
}

fn range_check(p: &Param) -> Option<TokenStream2> {
    if p.lower.is_none() && p.upper.is_none() && !p.finite {
        return None;
    }
    let bound = |b: &Option<Bound>| match b {
        Some(Bound {
            expr,
            inclusive: true,
        }) => quote!(::core::ops::Bound::Included(#expr)),
        Some(Bound {
            expr,
            inclusive: false,
        }) => quote!(::core::ops::Bound::Excluded(#expr)),
        None => quote!(::core::ops::Bound::Unbounded),
    };
    let (lo, hi) = (bound(&p.lower), bound(&p.upper));
    let (ident, name, unit, range) = (&p.ident, &p.name, &p.unit, range_text(p));
    let check = |value: TokenStream2| {
        quote! {
            ::triboflow_systems::params::check_range(#name, #unit, #value, #lo, #hi, #range)?;
        }
    };
    Some(if p.optional {
        let c = check(quote!(value));
        quote! {
            if let ::core::option::Option::Some(value) = self.#ident {
                #c
            }
        }
    } else {
        check(quote!(self.#ident))
    })
}
