"""A hand-built 4-bus feeder: S -L1- B1 -L2- B2 -L3- B3, breaker on L1, fuses on L2 and L3.

Each line is 75 m, so it carries exactly one pole (components: pole:L1:1, pole:L2:1, pole:L3:1,
then the service transformers xfmr:B1, xfmr:B2, xfmr:B3). Loads: 100 kW at B1, 200 kW at B2
(critical), 300 kW at B3 (critical). One depot at the source.
"""

from __future__ import annotations

FILES = {
    "buses.csv": """bus,x,y,base_kv_ll,n_phases,is_source
S,0,0,4.16,3,true
B1,1,0,4.16,3,false
B2,2,0,4.16,3,false
B3,3,0,4.16,3,false
""",
    "branches.csv": """element,element_type,from_bus,to_bus,phases,normally_open,bank
Line.L1,line,S,B1,3,false,
Line.L2,line,B1,B2,3,false,
Line.L3,line,B2,B3,3,false,
""",
    "lines.csv": """name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,r1_ohm_per_length_unit,x1_ohm_per_length_unit
L1,S,B1,3,0.075,km,,false,false,0.3,0.4
L2,B1,B2,3,0.075,km,,false,false,0.3,0.4
L3,B2,B3,3,0.075,km,,false,false,0.3,0.4
""",
    "loads.csv": """name,bus,kw,kvar
LD1,B1,100,30
LD2,B2,200,60
LD3,B3,300,90
""",
    "critical_loads.csv": """load,facility
LD2,clinic
LD3,shelter
""",
    "depots.csv": """name,x_km,y_km
D1,0,0
""",
    "protection.csv": """device,branch,kind
BRK,L1,breaker
F2,L2,fuse
F3,L3,fuse
""",
    "settings.csv": """key,value
name,tiny4
territory_across_km,3
""",
}

POLE_L1, POLE_L2, POLE_L3, XF_B1, XF_B2, XF_B3 = range(6)


def write_tiny_feeder(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in FILES.items():
        (folder / name).write_text(text)
    return folder
