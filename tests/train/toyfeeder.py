"""A hand-built 6-bus toy feeder for training tests.

S -L1- B1 -L2- B2 -L4- B4 -L5- B5 (trunk), lateral B1 -L3- B3 (fuse F3, critical clinic load),
fuse F4 on L4. Lines are 0.6 km (8 poles each) in a 20 km territory, so travel choices matter:
under hurricane damage greedy-value clearly beats random (about 71 vs 90 MWh ENS over the first
six validation seeds at a 96 h horizon, 2 crews).
"""

from __future__ import annotations

from pathlib import Path

FILES = {
    "buses.csv": """bus,x,y,base_kv_ll,n_phases,is_source
S,0,0,4.16,3,true
B1,1,0,4.16,3,false
B2,2,0,4.16,3,false
B3,1,1,4.16,3,false
B4,2,1,4.16,3,false
B5,2,2,4.16,3,false
""",
    "branches.csv": """element,element_type,from_bus,to_bus,phases,normally_open,bank
Line.L1,line,S,B1,3,false,
Line.L2,line,B1,B2,3,false,
Line.L3,line,B1,B3,3,false,
Line.L4,line,B2,B4,3,false,
Line.L5,line,B4,B5,3,false,
""",
    "lines.csv": """name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,r1_ohm_per_length_unit,x1_ohm_per_length_unit
L1,S,B1,3,0.6,km,,false,false,0.3,0.4
L2,B1,B2,3,0.6,km,,false,false,0.3,0.4
L3,B1,B3,3,0.6,km,,false,false,0.3,0.4
L4,B2,B4,3,0.6,km,,false,false,0.3,0.4
L5,B4,B5,3,0.6,km,,false,false,0.3,0.4
""",
    "loads.csv": """name,bus,kw,kvar
LD1,B1,300,90
LD2,B2,200,60
LD3,B3,400,120
LD4,B4,300,90
LD5,B5,500,150
""",
    "critical_loads.csv": """load,facility
LD3,clinic
""",
    "depots.csv": """name,x_km,y_km
D1,0,0
""",
    "protection.csv": """device,branch,kind
BRK,L1,breaker
F3,L3,fuse
F4,L4,fuse
""",
    "settings.csv": """key,value
name,toy6
territory_across_km,20
""",
}


def write_toy_feeder(folder) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in FILES.items():
        (folder / name).write_text(text)
    return folder
