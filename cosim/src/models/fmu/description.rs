//! What emslev reads of an FMU's `modelDescription.xml`, for FMI 2.0 and 3.0 alike: the
//! version, the co-simulation interface, the variables (name, value reference, type,
//! causality, variability, start values, array dimensions) and which inputs each output
//! depends on directly (a Mealy port) — FMI 2.0 §2.2.8 `<ModelStructure><Outputs>`, FMI 3.0
//! §2.4.8 `<ModelStructure><Output dependencies=…>`; no `dependencies` attribute means the
//! output may depend on every input.

use super::error::FmuError;

/// The FMI major version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    /// FMI 2.0.
    Fmi2,
    /// FMI 3.0.
    Fmi3,
}

impl Version {
    /// `2.0` or `3.0`.
    pub fn name(self) -> &'static str {
        match self {
            Version::Fmi2 => "2.0",
            Version::Fmi3 => "3.0",
        }
    }
}

/// A variable's type, as far as emslev moves values of it (every value travels as an f64).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// FMI 3.0 `Float64`, FMI 2.0 `Real`.
    Float64,
    /// FMI 3.0 `Float32`.
    Float32,
    /// FMI 3.0 `Int8` … `Int64`, FMI 2.0 `Integer` and `Enumeration` (as Int32 or Int64).
    Int(u8),
    /// FMI 3.0 `UInt8` … `UInt64`.
    UInt(u8),
    /// `Boolean`.
    Boolean,
    /// `String`, `Binary`, `Clock`: not carried by emslev's ports or parameters.
    Other(&'static str),
}

impl VarType {
    /// The type's name in the model description.
    pub fn name(self, v: Version) -> String {
        match (self, v) {
            (VarType::Float64, Version::Fmi2) => "Real".into(),
            (VarType::Float64, _) => "Float64".into(),
            (VarType::Float32, _) => "Float32".into(),
            (VarType::Int(_), Version::Fmi2) => "Integer".into(),
            (VarType::Int(b), _) => format!("Int{b}"),
            (VarType::UInt(b), _) => format!("UInt{b}"),
            (VarType::Boolean, _) => "Boolean".into(),
            (VarType::Other(n), _) => n.into(),
        }
    }

    /// Whether it is a floating-point type (what a port carries).
    pub fn is_float(self) -> bool {
        matches!(self, VarType::Float64 | VarType::Float32)
    }
}

/// `causality`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// `parameter`.
    Parameter,
    /// `calculatedParameter`.
    CalculatedParameter,
    /// `structuralParameter` (FMI 3.0).
    StructuralParameter,
    /// `input`.
    Input,
    /// `output`.
    Output,
    /// `local`.
    Local,
    /// `independent`.
    Independent,
}

impl Causality {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "parameter" => Self::Parameter,
            "calculatedParameter" => Self::CalculatedParameter,
            "structuralParameter" => Self::StructuralParameter,
            "input" => Self::Input,
            "output" => Self::Output,
            "local" => Self::Local,
            "independent" => Self::Independent,
            _ => return None,
        })
    }

    /// The name in the model description.
    pub fn name(self) -> &'static str {
        match self {
            Self::Parameter => "parameter",
            Self::CalculatedParameter => "calculatedParameter",
            Self::StructuralParameter => "structuralParameter",
            Self::Input => "input",
            Self::Output => "output",
            Self::Local => "local",
            Self::Independent => "independent",
        }
    }
}

/// `variability`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// `constant`.
    Constant,
    /// `fixed`.
    Fixed,
    /// `tunable`.
    Tunable,
    /// `discrete`.
    Discrete,
    /// `continuous`.
    Continuous,
}

impl Variability {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "constant" => Self::Constant,
            "fixed" => Self::Fixed,
            "tunable" => Self::Tunable,
            "discrete" => Self::Discrete,
            "continuous" => Self::Continuous,
            _ => return None,
        })
    }

    /// The name in the model description.
    pub fn name(self) -> &'static str {
        match self {
            Self::Constant => "constant",
            Self::Fixed => "fixed",
            Self::Tunable => "tunable",
            Self::Discrete => "discrete",
            Self::Continuous => "continuous",
        }
    }
}

/// One array dimension (FMI 3.0 `<Dimension>`): a fixed size or a structural parameter's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    /// `start="n"`.
    Fixed(u64),
    /// `valueReference="vr"`: the size is that structural parameter's value.
    Of(u32),
}

/// One variable of the model description.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// Name.
    pub name: String,
    /// Value reference.
    pub vr: u32,
    /// Type.
    pub ty: VarType,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// Start values (one for a scalar, the array's elements in row-major order; empty when
    /// none is given).
    pub start: Vec<f64>,
    /// Array dimensions (empty for a scalar).
    pub dims: Vec<Dimension>,
    /// Unit (its `unit` or `declaredType` name), if any.
    pub unit: Option<String>,
    /// Description.
    pub description: Option<String>,
}

impl Variable {
    /// Whether it can be set before initialisation as a parameter of the block: a parameter
    /// (or structural parameter) whose variability is `fixed` or `tunable`.
    pub fn is_settable_parameter(&self) -> bool {
        matches!(
            self.causality,
            Causality::Parameter | Causality::StructuralParameter
        ) && matches!(self.variability, Variability::Fixed | Variability::Tunable)
    }
}

/// The co-simulation interface.
#[derive(Debug, Clone, PartialEq)]
pub struct CoSimulation {
    /// `modelIdentifier`: the shared library's name.
    pub model_identifier: String,
    /// `canHandleVariableCommunicationStepSize`.
    pub variable_step: bool,
    /// FMI 3.0 `fixedInternalStepSize`, if given.
    pub fixed_internal_step: Option<f64>,
}

/// What emslev reads of a model description.
#[derive(Debug, Clone, PartialEq)]
pub struct Description {
    /// FMI version.
    pub version: Version,
    /// `fmiVersion` as written.
    pub version_text: String,
    /// `modelName`.
    pub model_name: String,
    /// FMI 2.0 `guid` or FMI 3.0 `instantiationToken`.
    pub token: String,
    /// The co-simulation interface.
    pub co_simulation: CoSimulation,
    /// `<DefaultExperiment stepSize>`, if given.
    pub default_step: Option<f64>,
    /// The variables, in document order.
    pub variables: Vec<Variable>,
    /// Per output (by value reference): the value references of the inputs it depends on
    /// directly, or `None` for every input (no `dependencies` attribute).
    pub output_dependencies: Vec<(u32, Option<Vec<u32>>)>,
}

fn attr<'a>(n: roxmltree::Node<'a, '_>, name: &str) -> Option<&'a str> {
    n.attribute(name)
}

fn bad(msg: impl Into<String>) -> FmuError {
    FmuError::Description(msg.into())
}

fn parse_f64s(s: &str, what: &str) -> Result<Vec<f64>, FmuError> {
    s.split_whitespace()
        .map(|t| match t {
            "true" => Ok(1.0),
            "false" => Ok(0.0),
            _ => t
                .parse::<f64>()
                .map_err(|_| bad(format!("{what}: `{t}` is not a number"))),
        })
        .collect()
}

fn parse_vr(n: roxmltree::Node<'_, '_>, what: &str) -> Result<u32, FmuError> {
    let v =
        attr(n, "valueReference").ok_or_else(|| bad(format!("{what} has no valueReference")))?;
    v.parse()
        .map_err(|_| bad(format!("{what}: valueReference `{v}` is not a number")))
}

impl Description {
    /// Parses a model description.
    pub fn parse(xml: &str) -> Result<Self, FmuError> {
        let doc = roxmltree::Document::parse(xml).map_err(|e| FmuError::Xml(e.to_string()))?;
        let root = doc.root_element();
        if root.tag_name().name() != "fmiModelDescription" {
            return Err(bad(format!(
                "the root element is <{}>, not <fmiModelDescription>",
                root.tag_name().name()
            )));
        }
        let version_text = attr(root, "fmiVersion")
            .ok_or_else(|| bad("<fmiModelDescription> has no fmiVersion"))?
            .to_string();
        let version = if version_text == "2.0" {
            Version::Fmi2
        } else if version_text.starts_with("3.") {
            Version::Fmi3
        } else {
            return Err(FmuError::Version(version_text));
        };
        let model_name = attr(root, "modelName").unwrap_or("").to_string();
        let token = attr(
            root,
            match version {
                Version::Fmi2 => "guid",
                Version::Fmi3 => "instantiationToken",
            },
        )
        .unwrap_or("")
        .to_string();
        let child = |name: &str| root.children().find(|c| c.has_tag_name(name));
        let cs = child("CoSimulation").ok_or(FmuError::NoCoSimulation)?;
        let flag = |n: roxmltree::Node<'_, '_>, a: &str| attr(n, a) == Some("true");
        let co_simulation = CoSimulation {
            model_identifier: attr(cs, "modelIdentifier")
                .ok_or_else(|| bad("<CoSimulation> has no modelIdentifier"))?
                .to_string(),
            variable_step: flag(cs, "canHandleVariableCommunicationStepSize"),
            fixed_internal_step: attr(cs, "fixedInternalStepSize").and_then(|s| s.parse().ok()),
        };
        let default_step = child("DefaultExperiment")
            .and_then(|d| attr(d, "stepSize"))
            .and_then(|s| s.parse().ok());
        let vars = child("ModelVariables").ok_or_else(|| bad("no <ModelVariables>"))?;
        let mut variables = Vec::new();
        for v in vars.children().filter(|c| c.is_element()) {
            variables.push(match version {
                Version::Fmi2 => Self::fmi2_variable(v)?,
                Version::Fmi3 => Self::fmi3_variable(v)?,
            });
        }
        let mut output_dependencies = Vec::new();
        if let Some(ms) = child("ModelStructure") {
            match version {
                Version::Fmi2 => {
                    if let Some(outs) = ms.children().find(|c| c.has_tag_name("Outputs")) {
                        for u in outs.children().filter(|c| c.has_tag_name("Unknown")) {
                            let idx = |s: &str| -> Result<u32, FmuError> {
                                let i: usize = s.parse().map_err(|_| {
                                    bad(format!("<Outputs><Unknown>: index `{s}` is not a number"))
                                })?;
                                variables
                                    .get(i.wrapping_sub(1))
                                    .map(|v| v.vr)
                                    .ok_or_else(|| {
                                        bad(format!("<Outputs><Unknown>: no variable {i}"))
                                    })
                            };
                            let out = idx(attr(u, "index").unwrap_or(""))?;
                            let deps = match attr(u, "dependencies") {
                                None => None,
                                Some(d) => Some(
                                    d.split_whitespace()
                                        .map(idx)
                                        .collect::<Result<Vec<_>, _>>()?,
                                ),
                            };
                            output_dependencies.push((out, deps));
                        }
                    }
                }
                Version::Fmi3 => {
                    for o in ms.children().filter(|c| c.has_tag_name("Output")) {
                        let out = parse_vr(o, "<Output>")?;
                        let deps = match attr(o, "dependencies") {
                            None => None,
                            Some(d) => Some(
                                d.split_whitespace()
                                    .map(|t| {
                                        t.parse().map_err(|_| {
                                            bad(format!("<Output> dependencies: `{t}`"))
                                        })
                                    })
                                    .collect::<Result<Vec<u32>, _>>()?,
                            ),
                        };
                        output_dependencies.push((out, deps));
                    }
                }
            }
        }
        Ok(Self {
            version,
            version_text,
            model_name,
            token,
            co_simulation,
            default_step,
            variables,
            output_dependencies,
        })
    }

    fn fmi2_variable(v: roxmltree::Node<'_, '_>) -> Result<Variable, FmuError> {
        let name = attr(v, "name")
            .ok_or_else(|| bad("a <ScalarVariable> has no name"))?
            .to_string();
        let what = format!("variable `{name}`");
        let vr = parse_vr(v, &what)?;
        let causality = attr(v, "causality").unwrap_or("local");
        let causality = Causality::parse(causality)
            .ok_or_else(|| bad(format!("{what}: causality `{causality}`")))?;
        let variability = attr(v, "variability").unwrap_or("continuous");
        let variability = Variability::parse(variability)
            .ok_or_else(|| bad(format!("{what}: variability `{variability}`")))?;
        let t = v
            .children()
            .find(|c| c.is_element())
            .ok_or_else(|| bad(format!("{what} has no type element")))?;
        let ty = match t.tag_name().name() {
            "Real" => VarType::Float64,
            "Integer" | "Enumeration" => VarType::Int(32),
            "Boolean" => VarType::Boolean,
            "String" => VarType::Other("String"),
            other => return Err(bad(format!("{what}: unknown type <{other}>"))),
        };
        let start = match attr(t, "start") {
            Some(s) if ty != VarType::Other("String") => parse_f64s(s, &what)?,
            _ => Vec::new(),
        };
        Ok(Variable {
            name,
            vr,
            ty,
            causality,
            variability,
            start,
            dims: Vec::new(),
            unit: attr(t, "unit")
                .or_else(|| attr(t, "declaredType"))
                .map(str::to_string),
            description: attr(v, "description").map(str::to_string),
        })
    }

    fn fmi3_variable(v: roxmltree::Node<'_, '_>) -> Result<Variable, FmuError> {
        let tag = v.tag_name().name();
        let name = attr(v, "name")
            .ok_or_else(|| bad(format!("a <{tag}> has no name")))?
            .to_string();
        let what = format!("variable `{name}`");
        let ty = match tag {
            "Float64" => VarType::Float64,
            "Float32" => VarType::Float32,
            "Int8" => VarType::Int(8),
            "Int16" => VarType::Int(16),
            "Int32" => VarType::Int(32),
            "Int64" => VarType::Int(64),
            "UInt8" => VarType::UInt(8),
            "UInt16" => VarType::UInt(16),
            "UInt32" => VarType::UInt(32),
            "UInt64" => VarType::UInt(64),
            "Boolean" => VarType::Boolean,
            "Enumeration" => VarType::Int(64),
            "String" => VarType::Other("String"),
            "Binary" => VarType::Other("Binary"),
            "Clock" => VarType::Other("Clock"),
            other => return Err(bad(format!("{what}: unknown type <{other}>"))),
        };
        let vr = parse_vr(v, &what)?;
        let causality = attr(v, "causality").unwrap_or("local");
        let causality = Causality::parse(causality)
            .ok_or_else(|| bad(format!("{what}: causality `{causality}`")))?;
        let default_var = if ty.is_float() {
            "continuous"
        } else {
            "discrete"
        };
        let variability = attr(v, "variability").unwrap_or(default_var);
        let variability = Variability::parse(variability)
            .ok_or_else(|| bad(format!("{what}: variability `{variability}`")))?;
        let start = match attr(v, "start") {
            Some(s) if !matches!(ty, VarType::Other(_)) => parse_f64s(s, &what)?,
            _ => Vec::new(),
        };
        let mut dims = Vec::new();
        for d in v.children().filter(|c| c.has_tag_name("Dimension")) {
            dims.push(match (attr(d, "start"), attr(d, "valueReference")) {
                (Some(s), _) => Dimension::Fixed(
                    s.parse()
                        .map_err(|_| bad(format!("{what}: dimension `{s}`")))?,
                ),
                (None, Some(_)) => Dimension::Of(parse_vr(d, &format!("{what}'s <Dimension>"))?),
                (None, None) => {
                    return Err(bad(format!(
                        "{what}: a <Dimension> with neither start nor valueReference"
                    )))
                }
            });
        }
        Ok(Variable {
            name,
            vr,
            ty,
            causality,
            variability,
            start,
            dims,
            unit: attr(v, "unit")
                .or_else(|| attr(v, "declaredType"))
                .map(str::to_string),
            description: attr(v, "description").map(str::to_string),
        })
    }

    /// The variable named `name`.
    pub fn variable(&self, name: &str) -> Option<&Variable> {
        self.variables.iter().find(|v| v.name == name)
    }

    /// The variable with value reference `vr`.
    pub fn by_vr(&self, vr: u32) -> Option<&Variable> {
        self.variables.iter().find(|v| v.vr == vr)
    }

    /// The number of elements of a variable, its dimensions given by fixed sizes or by the
    /// structural parameters' values `structural(vr)` (their start values unless set).
    pub fn elements(&self, v: &Variable, structural: &dyn Fn(u32) -> Option<f64>) -> usize {
        v.dims
            .iter()
            .map(|d| match *d {
                Dimension::Fixed(n) => n as usize,
                Dimension::Of(vr) => structural(vr)
                    .or_else(|| self.by_vr(vr).and_then(|p| p.start.first().copied()))
                    .map_or(0, |x| x.max(0.0) as usize),
            })
            .product()
    }

    /// Whether output `out` depends directly on input `input` (a Mealy path).
    pub fn depends(&self, out: u32, input: u32) -> bool {
        match self.output_dependencies.iter().find(|(o, _)| *o == out) {
            Some((_, Some(deps))) => deps.contains(&input),
            // No dependencies attribute, or an output the structure does not list: FMI says
            // it may depend on every input.
            Some((_, None)) | None => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_fmi2_description_gives_variables_and_dependencies() {
        let xml = r#"<?xml version="1.0"?>
<fmiModelDescription fmiVersion="2.0" modelName="M" guid="{1}">
  <CoSimulation modelIdentifier="M" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="1" causality="input"><Real start="2"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="2" causality="parameter" variability="fixed"><Real start="3" unit="N/m"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="z" valueReference="4" causality="output"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3" dependencies="1"/><Unknown index="4" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>"#;
        let d = Description::parse(xml).unwrap();
        assert_eq!(d.version, Version::Fmi2);
        assert_eq!(d.default_step, Some(0.01));
        assert!(d.co_simulation.variable_step);
        let k = d.variable("k").unwrap();
        assert!(k.is_settable_parameter());
        assert_eq!(k.start, vec![3.0]);
        assert_eq!(k.unit.as_deref(), Some("N/m"));
        // y depends on u (index 1 is vr 1); z on nothing.
        assert!(d.depends(3, 1));
        assert!(!d.depends(4, 1));
    }

    #[test]
    fn bad_descriptions_are_named() {
        assert!(matches!(
            Description::parse("<fmiModelDescription"),
            Err(FmuError::Xml(_))
        ));
        assert!(matches!(
            Description::parse(r#"<fmiModelDescription fmiVersion="1.0"/>"#),
            Err(FmuError::Version(v)) if v == "1.0"
        ));
        assert!(matches!(
            Description::parse(
                r#"<fmiModelDescription fmiVersion="3.0"><ModelExchange modelIdentifier="m"/></fmiModelDescription>"#
            ),
            Err(FmuError::NoCoSimulation)
        ));
    }
}
