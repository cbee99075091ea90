"""Vehicle profiles (schema v2): the car, its buses, its sources, and which signals feed each channel.

Schema: docs/contracts.md ("Vehicle profile"); JSON Schema for editors: docs/profile.schema.json
(`profile_json_schema()`). Every v1 profile is a v2 profile with one source and no bus rules.
Two layers: `ProfileFile` (pydantic) is the YAML exactly as written, with types and ranges;
`load_profile` checks it and resolves it into a frozen `VehicleProfile` (every channel knows its
source, v1 spellings become v2 ones) and checks what spans keys (sources used, buses named, offsets
anchored). All raise `ProfileError` with one line naming the profile file and the problem.

Modules and their public names:
    schema      the file as written (ProfileFile, VehicleParams, CanSource, TableSource, ... pydantic
                models), SCHEMA_VERSION, KINDS, profile_json_schema, write_json_schema
    resolved    the resolved VehicleProfile, ChannelSpec, SourceSpec, MessageRules, FEATURES
    load        load_profile, profile_from_dict: loading, the one-line errors, the checks across keys
    dbc         check_against_dbc: every message and signal the profile names is in the DBC
    transforms  the per-channel transforms a profile may name (TRANSFORMS, apply, unwrap, GEODETIC)
    geodesy     latitude/longitude <-> local map metres (transverse Mercator) and the meridian convergence of headings
    draft       `ddk profile init` (draft_from_csv, draft_from_dbc, to_yaml) and `ddk profile check` (check)
"""
